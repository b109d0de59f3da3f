//! policy-runtime (under construction).
