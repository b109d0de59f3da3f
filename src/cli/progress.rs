//! Progress bars of the long subcommands (`eval`, `eval bench`, `vessel generate
//! --all-presets`), drawn on stderr for a person at a terminal and nowhere else: with `--json`,
//! or when stderr is a pipe or a file (tests, scripts, CI logs), a bar is hidden and the output
//! is byte for byte what it was without one.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

const TEMPLATE: &str = "{msg} [{bar:30}] {pos}/{len} {elapsed} (eta {eta})";

/// A bar of `len` steps labelled `what`; hidden when `machine_output` (the command's `--json`)
/// or when stderr is not a terminal.
pub fn bar(len: u64, what: &str, machine_output: bool) -> ProgressBar {
    if machine_output || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    // A literal template: a typo in it is a programming error, which the unit test meets first.
    bar.set_style(
        ProgressStyle::with_template(TEMPLATE)
            .expect("valid progress template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_owned());
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_output_never_draws_a_bar() {
        assert!(bar(10, "episodes", true).is_hidden());
    }

    #[test]
    fn the_template_parses() {
        // Built directly: `bar` hides itself under a test harness whose stderr is captured.
        ProgressStyle::with_template(TEMPLATE).unwrap();
    }
}
