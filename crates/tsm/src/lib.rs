//! tsm (under construction).
