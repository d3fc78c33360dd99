//! Build script shared by every crate that links libtorch through tch (set
//! with `build = "../../build/link_libtorch.rs"` in its Cargo.toml).
//!
//! DESIGN.md: the libtorch of PyPI's torch wheel needs two link arguments that
//! torch-sys does not give the final binaries: an rpath to the wheel's
//! `torch/lib`, so the binary runs without `LD_LIBRARY_PATH`, and
//! `--no-as-needed -ltorch`, so the linker keeps `libtorch.so` (and through it
//! the CUDA library) although no symbol of it is referenced directly.

fn main() {
    let lib = std::env::var("DEP_TCH_LIBTORCH_LIB")
        .expect("torch-sys exports DEP_TCH_LIBTORCH_LIB; depend on torch-sys directly");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
    println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
    println!("cargo:rustc-link-arg=-ltorch");
    println!("cargo:rustc-env=PLANNABLE_LIBTORCH_LIB={lib}");
}
