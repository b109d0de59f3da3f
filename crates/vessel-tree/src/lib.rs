//! vessel-tree (under construction).
