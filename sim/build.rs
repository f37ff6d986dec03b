//! With the `mujoco` feature: put the directory of the MuJoCo library mujoco-rs links against
//! (`MUJOCO_DYNAMIC_LINK_DIR`, by default the link scripts/mujoco-lib.sh makes to the `mujoco`
//! Python package's library) on the rpath of this package's binaries, tests and benches, so
//! that they find `libmujoco.so.3.17.0` when they run. Without the feature it does nothing.

use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-env-changed=CARGO_FEATURE_MUJOCO");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from) else {
        println!(
            "cargo::warning=slimdog-sim: MUJOCO_DYNAMIC_LINK_DIR is not set (.cargo/config.toml sets it): the binaries will need LD_LIBRARY_PATH to find libmujoco"
        );
        return;
    };
    let lib = dir.join("libmujoco.so");
    println!("cargo::rerun-if-changed={}", lib.display());
    // The link's target: the library itself, in the Python package's directory.
    let real = std::fs::canonicalize(&lib).unwrap_or(lib);
    let real_dir = real.parent().map(PathBuf::from).unwrap_or(dir);
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", real_dir.display());
}
