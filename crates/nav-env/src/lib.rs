//! nav-env (under construction).
