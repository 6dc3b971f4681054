//! STM32F407 board HAL (being written).
