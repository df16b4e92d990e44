//! Generates the MuJoCo FFI with bindgen from the headers of the library we link.
//!
//! Where MuJoCo lives: `MUJOCO_DIR` (a folder with `include/mujoco/mujoco.h` and
//! `lib/libmujoco.so`, as `scripts/setup` lays out from the PyPI wheel), else the system
//! (`/usr/include/mujoco`, the default linker path).
use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DIR");
    println!("cargo:rerun-if-changed=build.rs");
    let (include_dir, lib_dir) = match env::var_os("MUJOCO_DIR") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            let include = dir.join("include");
            let lib = dir.join("lib");
            if !include.join("mujoco/mujoco.h").exists() {
                panic!(
                    "MUJOCO_DIR={} has no include/mujoco/mujoco.h; run scripts/setup",
                    dir.display()
                );
            }
            (include, Some(lib))
        }
        None => {
            let sys = PathBuf::from("/usr/include");
            if !sys.join("mujoco/mujoco.h").exists() {
                panic!(
                    "MuJoCo not found: set MUJOCO_DIR (scripts/setup writes it to .cargo/config.toml) \
                     or install MuJoCo >= 3 system-wide"
                );
            }
            (sys, None)
        }
    };
    if let Some(lib) = &lib_dir {
        println!("cargo:rustc-link-search=native={}", lib.display());
        // Lets downstream build scripts find the library too.
        println!("cargo:lib_dir={}", lib.display());
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
    let header = include_dir.join("mujoco/mujoco.h");
    println!("cargo:rerun-if-changed={}", header.display());

    let bindings = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{}", include_dir.display()))
        .allowlist_function("mj_.*|mjs_.*|mjd_.*|mju_.*|mjv_.*|mjr_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .derive_default(true)
        .layout_tests(false)
        .prepend_enum_name(false)
        .generate_comments(false)
        .generate()
        .expect("bindgen failed on mujoco.h");
    let out = PathBuf::from(env::var("OUT_DIR").unwrap()).join("bindings.rs");
    bindings.write_to_file(out).expect("cannot write bindings");
}
