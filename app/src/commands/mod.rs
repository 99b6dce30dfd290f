//! The torch-free commands, one file each; [`run`] dispatches. The model
//! commands are named here too ([`MODEL_COMMANDS`]), so `selfsense --help`
//! lists them, and [`run_model_part`] hands them to `selfsense-torch`.

pub mod args;
pub mod dataset;
pub mod export;
pub mod import;
pub mod info;
pub mod label;
pub mod record;
pub mod recover;
pub mod sim;

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{CommandFactory as _, FromArgMatches as _, Parser, Subcommand};

/// A Baxter robot's sense of self: record what it sees and feels, label it,
/// train the paper's network, and watch it predict in Rerun.
// Generic over its commands: `selfsense-torch` adds the model commands to
// these, under the same top level. (A doc comment here would be help text.)
#[derive(Debug, Parser)]
#[command(name = "selfsense", version, long_version = long_version(), propagate_version = true)]
pub struct Cli<C: Subcommand = Command> {
    /// More log output on stderr (-v info, -vv debug); `SELFSENSE_LOG` overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// What to do.
    #[command(subcommand)]
    pub command: C,
}

/// The commands that need no libtorch.
#[derive(Debug, Subcommand)]
#[allow(
    clippy::large_enum_variant,
    reason = "parsed once per process, and a boxed variant would only move the flags to the heap"
)]
#[allow(
    missing_docs,
    reason = "clap shows each variant's `Args` doc comment as its help, which a doc comment here would replace"
)]
pub enum Command {
    Sim(sim::Args),
    Record(args::Checked<record::Args>),
    Import(args::Checked<import::Args>),
    Info(info::Args),
    Recover(recover::Args),
    Label(label::Args),
    Dataset(dataset::Args),
    Export(export::Args),
}

/// Runs one torch-free command.
pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Sim(args) => sim::run(&args),
        Command::Record(args) => record::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Recover(args) => recover::run(&args),
        Command::Label(args) => label::run(&args),
        Command::Dataset(args) => dataset::run(&args),
        Command::Export(args) => export::run(&args),
    }
}

/// The commands `selfsense-torch` runs, with the line `--help` shows for
/// each: both executables list them from here.
pub const MODEL_COMMANDS: [(&str, &str); 9] = [
    (
        "train",
        "`selfsense train dataset/ --group 1 -o runs/group1`: train the paper's vision + \
         proprioception network on one leave-one-scene-out group, keeping the best checkpoint \
         by validation accuracy",
    ),
    (
        "eval",
        "`selfsense eval --model runs/group1 dataset/ -o runs/group1/eval`: accuracy on the \
         group's unseen scene, with confusion matrices overall and per confounding case",
    ),
    (
        "saliency",
        "`selfsense saliency --model runs/group1 dataset/ -o saliency/`: gradient saliency \
         (vanilla and guided) of the image for the predicted class, as maps and overlays",
    ),
    (
        "weights-mi",
        "`selfsense weights-mi runs/group1 runs/group2 runs/group3 runs/group4 -o mi/`: mutual \
         information between the group models' final-layer weights, as a table and joint \
         histograms",
    ),
    (
        "experiment",
        "`selfsense experiment dataset/ -o exp/ --epochs 3`: the paper's whole protocol (train \
         and evaluate every leave-one-scene-out group, saliency, mutual information) as \
         `exp/report.md`",
    ),
    (
        "infer",
        "`selfsense infer --model runs/g1 --source sim`: the network on every synchronised \
         sample, streamed to Rerun with a saliency overlay, the truth or label, the joints and \
         the latency",
    ),
    (
        "review",
        "`selfsense review session.mcap --model runs/g1`: a recording with its labels, ground \
         truth and predictions as one recording in Rerun, the disagreements listed",
    ),
    (
        "demo",
        "`selfsense demo`: the whole product on the simulated robot, from recording to live \
         inference in the Rerun web viewer",
    ),
    (
        "bench",
        "`selfsense bench startup`: measure a stage against a baseline taken in the same run \
         and print the ratios that BENCHMARKS.md reports",
    ),
];

/// The model part's executable, beside this one.
pub const MODEL_PART: &str = "selfsense-torch";

/// The whole command line as `selfsense` shows it: the torch-free commands,
/// and each model command as a stand-in that takes any arguments (its own
/// help comes from the model part).
#[must_use]
pub fn command() -> clap::Command {
    MODEL_COMMANDS
        .iter()
        .fold(Cli::<Command>::command(), |cli, &(name, about)| {
            cli.subcommand(
                clap::Command::new(name)
                    .about(about)
                    .disable_help_flag(true)
                    .disable_version_flag(true)
                    .arg(
                        clap::Arg::new("args")
                            .num_args(0..)
                            .trailing_var_arg(true)
                            .allow_hyphen_values(true)
                            .value_parser(clap::value_parser!(OsString)),
                    ),
            )
        })
}

/// What `selfsense`'s command line asks for.
#[derive(Debug)]
pub enum Parsed {
    /// A torch-free command, parsed.
    Here(Box<Cli>),
    /// A model command: the model part runs the same arguments.
    ModelPart(&'static str),
}

/// Parses the process's arguments as `selfsense` does; `--help`, `--version`
/// and usage errors print and exit as clap does.
#[must_use]
pub fn parse() -> Parsed {
    let raw: Vec<OsString> = std::env::args_os().collect();
    // `selfsense help train` is the model part's to answer.
    if let [_, help, name, ..] = raw.as_slice()
        && help == "help"
        && let Some(model) = model_command(name)
    {
        return Parsed::ModelPart(model);
    }
    let matches = command().get_matches_from(raw);
    if let Some(model) = matches
        .subcommand_name()
        .and_then(|n| model_command(n.as_ref()))
    {
        return Parsed::ModelPart(model);
    }
    match Cli::from_arg_matches(&matches) {
        Ok(cli) => Parsed::Here(Box::new(cli)),
        Err(error) => exit_with_usage(error, command(), &matches),
    }
}

/// Prints `error` (found after clap's own checks: a flag given in a mode
/// that does not take it) with the usage of the subcommand `matches` names,
/// and exits with clap's code for it (2, a usage error).
pub fn exit_with_usage(
    error: clap::Error,
    mut cli: clap::Command,
    matches: &clap::ArgMatches,
) -> ! {
    cli.build();
    let name = matches.subcommand_name().unwrap_or_default().to_owned();
    match cli.find_subcommand_mut(&name) {
        Some(command) => error.format(command).exit(),
        None => error.format(&mut cli).exit(),
    }
}

fn model_command(name: &std::ffi::OsStr) -> Option<&'static str> {
    MODEL_COMMANDS.iter().map(|&(n, _)| n).find(|&n| name == n)
}

/// Where the model part is: `SELFSENSE_TORCH` when set, else beside this
/// executable.
pub fn model_part_path() -> anyhow::Result<PathBuf> {
    if let Some(path) = std::env::var_os("SELFSENSE_TORCH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(path));
    }
    let exe = std::env::current_exe().context("finding this executable's directory")?;
    Ok(exe.with_file_name(MODEL_PART))
}

/// The OpenMP wait policy live inference runs with when the environment
/// names none (`OMP_WAIT_POLICY`, or libgomp's own `GOMP_SPINCOUNT`).
///
/// libtorch's OpenMP threads spin on their cores between parallel regions
/// by default. Live inference runs two teams of them (the prediction and
/// the saliency thread) beside the frames' source and the viewer's
/// logging, so a spinning thread takes the core another one needs.
/// libgomp reads the policy when it is loaded, before any code of the
/// model part runs, so it is set here, for the process about to start.
pub const LIVE_WAIT_POLICY: &str = "PASSIVE";

/// Whether the model command `name`, given `args` (what follows it), runs
/// live inference: `infer`, `review` and `bench infer`.
#[must_use]
pub fn is_live_inference(name: &str, args: &[OsString]) -> bool {
    match name {
        "infer" | "review" => true,
        // Its options come before or after the target, and take values.
        "bench" => args.iter().any(|a| a == "infer"),
        _ => false,
    }
}

/// Replaces this process with the model part, given the same arguments;
/// returns only when it cannot be started. Live inference gets
/// [`LIVE_WAIT_POLICY`] unless the environment chose a policy itself.
pub fn run_model_part(name: &str) -> anyhow::Result<ExitCode> {
    use std::os::unix::process::CommandExt as _;
    let path = model_part_path()?;
    if !path.is_file() {
        anyhow::bail!(
            "`selfsense {name}` needs the model part, {MODEL_PART}, and there is none at {}. \
             This build has the torch-free commands only ({}). Install the model part with \
             `cargo install --locked --path app-torch` (it needs libtorch: see \
             docs/robot-pc.md), or set SELFSENSE_TORCH to its path.",
            path.display(),
            torch_free_names().join(", "),
        );
    }
    let args: Vec<OsString> = std::env::args_os().skip(1).collect();
    let mut command = std::process::Command::new(&path);
    let _ = command.arg0("selfsense").args(&args);
    let chosen = ["OMP_WAIT_POLICY", "GOMP_SPINCOUNT"]
        .iter()
        .any(|v| std::env::var_os(v).is_some());
    // What follows the command's name (options may come before it).
    let after = args
        .iter()
        .position(|a| a == name)
        .map_or(&[][..], |i| &args[i + 1..]);
    if !chosen && is_live_inference(name, after) {
        let _ = command.env("OMP_WAIT_POLICY", LIVE_WAIT_POLICY);
    }
    let error = command.exec();
    Err(error).with_context(|| format!("starting the model part {}", path.display()))
}

fn torch_free_names() -> Vec<String> {
    Cli::<Command>::command()
        .get_subcommands()
        .map(|c| c.get_name().to_owned())
        .collect()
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
    let part = match model_part_path() {
        Ok(path) if path.is_file() => format!("model part: {}", path.display()),
        Ok(path) => format!("model part: not installed (looked for {})", path.display()),
        Err(error) => format!("model part: {error}"),
    };
    format!("{}\n{part}", env!("CARGO_PKG_VERSION"))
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
