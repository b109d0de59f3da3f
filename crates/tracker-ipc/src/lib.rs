//! tracker-ipc (under construction).
