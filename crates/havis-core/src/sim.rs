//! Closed-loop simulation (placeholder, being written).
