//! havis-sim (being written).
