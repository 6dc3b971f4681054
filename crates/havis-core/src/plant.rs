//! Plant models (placeholder, being written).
