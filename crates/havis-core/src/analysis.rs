//! Closed-loop analysis (placeholder, being written).
