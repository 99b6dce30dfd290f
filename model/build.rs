//! Embeds libtorch's directory as an rpath so the binaries run without
//! `LD_LIBRARY_PATH`, and keeps `libtorch_cuda` linked (the linker would
//! drop it as unused, and libtorch then reports no GPU). torch-sys reports
//! the directory it linked against.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") else {
        return;
    };
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    if std::path::Path::new(&dir).join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
