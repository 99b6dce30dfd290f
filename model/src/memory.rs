//! Running out of memory as an error that says what to do.
//!
//! tch's tensor methods panic when libtorch throws, and an allocation that
//! fails (a GPU's memory full, or the process's own limit reached on the
//! CPU) is such a throw. [`guard`] runs a batch's work and turns that one
//! panic into [`Error::OutOfMemory`], which names the batch size that
//! failed and a smaller one to try; any other panic goes on as it was.

use std::cell::Cell;
use std::panic::{self, AssertUnwindSafe};
use std::sync::Once;

use tch::Device;

use crate::error::{Error, Result};

/// What libtorch says when an allocation fails, on the CPU and on the
/// GPU back-ends it has.
const OUT_OF_MEMORY: [&str; 5] = [
    "out of memory",
    "can't allocate memory",
    "not enough memory",
    "CUBLAS_STATUS_ALLOC_FAILED",
    "CUDNN_STATUS_ALLOC_FAILED",
];

thread_local! {
    /// Whether this thread is inside [`guard`]: its out-of-memory panics
    /// are reported as errors, so the panic hook stays quiet about them.
    static GUARDED: Cell<bool> = const { Cell::new(false) };
}

/// Whether `message` (a libtorch error's text) is a failed allocation.
#[must_use]
pub fn is_out_of_memory(message: &str) -> bool {
    let lower = message.to_ascii_lowercase();
    OUT_OF_MEMORY
        .iter()
        .any(|m| lower.contains(&m.to_ascii_lowercase()))
}

/// The panic's message, when it carries text.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> Option<&str> {
    payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
}

/// Installs, once, a panic hook that says nothing of an out-of-memory
/// panic inside [`guard`] (it becomes an error that is reported) and
/// leaves every other panic to the hook that was there.
fn quiet_hook() {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            let guarded = GUARDED.with(Cell::get);
            if guarded && panic_text(info.payload()).is_some_and(is_out_of_memory) {
                return;
            }
            previous(info);
        }));
    });
}

/// Runs `work` (one batch of `what`: "training", "evaluation"…, at
/// `batch_size` on `device`); a failed allocation inside it comes back as
/// [`Error::OutOfMemory`]. Other panics are resumed unchanged.
pub fn guard<T>(
    what: &'static str,
    batch_size: usize,
    device: Device,
    work: impl FnOnce() -> Result<T>,
) -> Result<T> {
    quiet_hook();
    let was = GUARDED.with(|g| g.replace(true));
    let outcome = panic::catch_unwind(AssertUnwindSafe(work));
    GUARDED.with(|g| g.set(was));
    match outcome {
        Ok(result) => result.map_err(|e| match e {
            Error::Torch(t) if is_out_of_memory(&t.to_string()) => {
                out_of_memory(what, batch_size, device, &t.to_string())
            }
            other => other,
        }),
        Err(payload) => match panic_text(&*payload) {
            Some(text) if is_out_of_memory(text) => {
                Err(out_of_memory(what, batch_size, device, text))
            }
            _ => panic::resume_unwind(payload),
        },
    }
}

fn out_of_memory(what: &'static str, batch_size: usize, device: Device, text: &str) -> Error {
    Error::OutOfMemory {
        what,
        batch_size,
        on_gpu: device.is_cuda() || device == Device::Mps,
        detail: libtorch_line(text),
    }
}

/// libtorch's own sentence, out of the panic's `Result::unwrap` wrapping
/// (where its line breaks are escaped), without the C++ stack trace after
/// it and the source location of the check before it.
fn libtorch_line(text: &str) -> String {
    let inner = text
        .split_once("Torch(\"")
        .map_or(text, |(_, rest)| rest.trim_end_matches("\")"));
    let first = inner
        .split("\\n")
        .next()
        .and_then(|l| l.lines().next())
        .unwrap_or_default()
        .trim();
    let first = match first.strip_prefix("[enforce fail at ") {
        Some(rest) => rest.split_once("] ").map_or(rest, |(_, after)| after),
        None => first,
    };
    first.strip_prefix("err == 0. ").unwrap_or(first).to_owned()
}

/// The advice [`Error::OutOfMemory`] gives: half the batch, or at batch 1
/// what else there is to do.
#[must_use]
pub fn advice(batch_size: usize, on_gpu: bool) -> String {
    if batch_size > 1 {
        format!(
            "pass --batch-size {} (half of {batch_size}) or smaller",
            batch_size / 2
        )
    } else if on_gpu {
        "it fails even at batch size 1: free the GPU's memory (another process may hold it), use a smaller image --size, or leave the GPU with --cpu".to_owned()
    } else {
        "it fails even at batch size 1: free the machine's memory, or use a smaller image --size"
            .to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libtorch_s_allocation_failures_are_recognised_and_others_are_not() {
        for text in [
            "CUDA out of memory. Tried to allocate 2.00 GiB (GPU 0; 79.1 GiB total capacity)",
            "DefaultCPUAllocator: can't allocate memory: you tried to allocate 822083584 bytes. Error code 12 (Cannot allocate memory)",
            "DefaultCPUAllocator: not enough memory: you tried to allocate 4 GB.",
            "CUDA error: CUBLAS_STATUS_ALLOC_FAILED when calling `cublasCreate(handle)`",
            "MPS backend out of memory (MPS allocated: 8 GB)",
        ] {
            assert!(is_out_of_memory(text), "{text}");
        }
        for text in [
            "shape '[2, 3]' is invalid for input of size 5",
            "Expected all tensors to be on the same device",
            "index out of range in self",
        ] {
            assert!(!is_out_of_memory(text), "{text}");
        }
    }

    #[test]
    fn an_allocation_panic_becomes_an_error_naming_the_batch_and_others_go_on() {
        let oom = guard("training", 64, Device::Cpu, || -> Result<()> {
            panic!(
                "called `Result::unwrap()` on an `Err` value: Torch(\"[enforce fail at alloc_cpu.cpp:127] err == 0. DefaultCPUAllocator: can't allocate memory: you tried to allocate 822083584 bytes. Error code 12 (Cannot allocate memory)\\nframe #0: c10::ThrowEnforceNotMet(…)\\n\")"
            )
        })
        .unwrap_err()
        .to_string();
        assert!(oom.contains("batch size 64"), "{oom}");
        assert!(oom.contains("--batch-size 32"), "{oom}");
        assert!(
            oom.contains("DefaultCPUAllocator: can't allocate memory"),
            "{oom}"
        );
        assert!(
            !oom.contains("frame #0") && !oom.contains("enforce fail"),
            "{oom}"
        );
        assert!(
            oom.contains("Error code 12 (Cannot allocate memory)); pass"),
            "{oom}"
        );

        let other = std::panic::catch_unwind(|| {
            guard("training", 64, Device::Cpu, || -> Result<()> {
                panic!("shape mismatch")
            })
        });
        assert!(other.is_err(), "a panic of another kind is not caught");
        assert_eq!(guard("training", 8, Device::Cpu, || Ok(5)).unwrap(), 5);
    }

    #[test]
    fn at_batch_one_it_says_what_else_to_do() {
        assert!(advice(1, true).contains("--cpu"));
        assert!(!advice(1, false).contains("--cpu"));
        assert!(advice(7, false).contains("--batch-size 3"));
    }
}
