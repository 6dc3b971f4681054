//! Neural network (placeholder, being written).
