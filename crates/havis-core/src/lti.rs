//! Discretisation (placeholder, being written).
