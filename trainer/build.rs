//! With the `mujoco` feature, MuJoCo's shared library is linked from `MUJOCO_DYNAMIC_LINK_DIR`
//! (`.mujoco/lib`, set in `.cargo/config.toml`, filled by `scripts/fetch_mujoco.sh`). An rpath to
//! that folder lets the trainer's binaries and tests find it without `LD_LIBRARY_PATH`.
//!
//! Without the library the build stops here with one line saying to run the script. (mujoco-rs's
//! own build script checks the same folder; cargo runs the two independently, so its panic may
//! be printed next to this line.)

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") else {
        println!(
            "cargo::error=the mujoco feature needs MuJoCo's library: run `bash scripts/fetch_mujoco.sh` \
             at the repository's root (MUJOCO_DYNAMIC_LINK_DIR is unset: is .cargo/config.toml there?)"
        );
        return;
    };
    let dir = std::path::PathBuf::from(dir);
    println!(
        "cargo::rerun-if-changed={}",
        dir.join("libmujoco.so").display()
    );
    if !dir.join("libmujoco.so").exists() {
        println!(
            "cargo::error=the mujoco feature needs MuJoCo's library, and {} has none: run `bash scripts/fetch_mujoco.sh` first",
            dir.display()
        );
        return;
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
