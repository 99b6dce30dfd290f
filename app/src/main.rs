//! `selfsense`, the torch-free executable: it runs `sim`, `record`, `info`,
//! `recover`, `label` and `dataset` itself and hands every model command to
//! `selfsense-torch` beside it, so neither `--help` nor a recording loads
//! libtorch. Exit codes are listed in the library's documentation.

use std::process::ExitCode;

use selfsense::commands::{self, Parsed};

fn main() -> ExitCode {
    // 720p frames are allocated and freed dozens of times a second by the
    // DDS stack and the writer: keep them in the heap.
    selfsense_recorder::tuning::keep_large_blocks_in_heap();
    match commands::parse() {
        Parsed::Here(cli) => {
            selfsense::init_logging(cli.verbose);
            selfsense::finish(commands::run(cli.command))
        }
        // Returns only when the model part could not be started.
        Parsed::ModelPart(name) => selfsense::finish(commands::run_model_part(name)),
    }
}
