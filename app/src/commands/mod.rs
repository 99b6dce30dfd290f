//! One file per subcommand; [`run`] dispatches.

mod args;
mod bench;
mod dataset;
mod demo;
mod eval;
mod experiment;
mod infer;
mod info;
mod label;
mod record;
mod recover;
mod review;
mod saliency;
mod sim;
mod train;
mod weights_mi;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// A Baxter robot's sense of self: record what it sees and feels, label it,
/// train the paper's network, and watch it predict in Rerun.
#[derive(Debug, Parser)]
#[command(name = "selfsense", version, long_version = long_version(), propagate_version = true)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug); `SELFSENSE_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Sim(sim::Args),
    Record(record::Args),
    Info(info::Args),
    Recover(recover::Args),
    Label(label::Args),
    Dataset(dataset::Args),
    Train(train::Args),
    Eval(eval::Args),
    Saliency(saliency::Args),
    WeightsMi(weights_mi::Args),
    Experiment(experiment::Args),
    Infer(infer::Args),
    Review(review::Args),
    Demo(demo::Args),
    Bench(bench::Args),
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Sim(args) => sim::run(&args),
        Command::Record(args) => record::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Recover(args) => recover::run(&args),
        Command::Label(args) => label::run(&args),
        Command::Dataset(args) => dataset::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Saliency(args) => saliency::run(&args),
        Command::WeightsMi(args) => weights_mi::run(&args),
        Command::Experiment(args) => experiment::run(&args),
        Command::Infer(args) => infer::run(&args),
        Command::Review(args) => review::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Bench(args) => bench::run(&args),
    }
}

/// Text that came from a file (a session's description, topic names, an
/// error quoting them), safe to print on a terminal: control characters
/// (escape sequences, carriage returns, bells) and the bidirectional
/// overrides that reorder what is shown come out as `\u{1b}`, so a
/// crafted file cannot set the window title, clear the screen or fake lines.
#[must_use]
pub fn shown(text: &str) -> std::borrow::Cow<'_, str> {
    fn unsafe_to_show(c: char) -> bool {
        c.is_control() || matches!(c, '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
    }
    if !text.chars().any(unsafe_to_show) {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        if unsafe_to_show(c) {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    std::borrow::Cow::Owned(out)
}

fn long_version() -> String {
    format!(
        "{}\n{}",
        env!("CARGO_PKG_VERSION"),
        selfsense_model::runtime_summary()
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn file_text_is_shown_without_control_characters() {
        assert_eq!(super::shown("in_lab · ok"), "in_lab · ok");
        assert_eq!(
            super::shown("a\u{1b}]0;x\u{7}b\r\n\u{9b}c\u{202e}d"),
            "a\\u{1b}]0;x\\u{7}b\\u{d}\\u{a}\\u{9b}c\\u{202e}d"
        );
    }
}
