//! `selfsense saliency`.

use std::process::ExitCode;

/// `selfsense saliency runs/group1/best.safetensors dataset/ -o saliency/`: gradient saliency (vanilla and guided backpropagation) of the image input for the predicted class, as heatmaps over the frames.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Arguments of the finished command (not built yet).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

pub fn run(_args: &Args) -> anyhow::Result<ExitCode> {
    super::not_built("saliency", 7)
}
