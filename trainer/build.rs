//! With the `mujoco` feature, MuJoCo's shared library is linked from `MUJOCO_DYNAMIC_LINK_DIR`
//! (`.mujoco/lib`, set in `.cargo/config.toml`, filled by `scripts/fetch_mujoco.sh`). An rpath to
//! that folder lets the trainer's binaries and tests find it without `LD_LIBRARY_PATH`.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        let dir = std::path::PathBuf::from(dir);
        if !dir.join("libmujoco.so").exists() {
            println!(
                "cargo::warning=no libmujoco.so in {}: run scripts/fetch_mujoco.sh",
                dir.display()
            );
        }
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
    }
}
