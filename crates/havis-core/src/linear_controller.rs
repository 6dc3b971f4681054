//! Linear controller (placeholder, being written).
