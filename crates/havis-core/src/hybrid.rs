//! Hybrid controller (placeholder, being written).
