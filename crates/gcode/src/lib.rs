//! gcode (under construction).
