#![no_std]
//! havis-firmware (being written).
