//! Signal conditioning (placeholder, being written).
