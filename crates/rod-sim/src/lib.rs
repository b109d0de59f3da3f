//! rod-sim (under construction).
