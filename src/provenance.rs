//! What produced a result: the build (commit, dirty tree, features, numerics version) and the
//! machine (CPU model, gemm kernels, host). Written into every job's manifest and every shipped
//! results manifest.

use std::fs;

use serde_json::{Value, json};

/// The git commit this binary was built from (`unknown` outside a git checkout).
pub const COMMIT: &str = env!("OBSLEARN_COMMIT");
/// Whether the compiled sources differed from that commit: `true`, `false` or `unknown`.
pub const DIRTY: &str = env!("OBSLEARN_DIRTY");

/// git's hash of the Cargo.lock this binary was built with.
pub const LOCK_HASH: &str = env!("OBSLEARN_LOCK_HASH");
/// git's hash of the compiled sources' diff against `COMMIT` when `DIRTY`; empty otherwise.
pub const DIFF_HASH: &str = env!("OBSLEARN_DIFF_HASH");

/// Cargo features of this build that change what runs.
pub fn features() -> Vec<&'static str> {
    let mut out = Vec::new();
    if crate::learner::backend::WGPU_BUILT {
        out.push("wgpu");
    }
    out
}

/// The CPU model, from /proc/cpuinfo.
pub fn cpu_model() -> String {
    fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// The gemm kernels picked at run time. gemm (built with burn's `x86-v4`) takes its AVX-512
/// kernels where the CPU has AVX-512F, else AVX2 with FMA, else scalar ones; the kernels fix
/// the rounding of every matrix product, so results are bit-identical only between machines
/// with the same kernels.
pub fn gemm_kernels() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            "x86-v4 (AVX-512)"
        } else if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            "x86-v3 (AVX2, FMA)"
        } else {
            "x86 (SSE)"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

pub fn hostname() -> String {
    fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "unknown".into())
}

/// This process's command line, each word quoted for a shell where it needs it.
fn command_line() -> String {
    let words: Vec<String> = std::env::args_os()
        .map(|w| w.to_string_lossy().into_owned())
        .collect();
    shell_line(words.iter().map(String::as_str))
}

/// `words` as one shell command line to copy: a word of plain characters (`--set a.b=1e3`)
/// stays as it is, any other is quoted.
pub fn shell_line<'a>(words: impl IntoIterator<Item = &'a str>) -> String {
    words
        .into_iter()
        .map(|word| {
            let plain = !word.is_empty()
                && word
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_./=:,@+-%".contains(c));
            match shlex::try_quote(word) {
                Ok(quoted) if !plain => quoted.into_owned(),
                _ => word.to_owned(),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The build and the machine, as JSON fields of a manifest.
pub fn describe() -> Value {
    json!({
        "obslearn": env!("CARGO_PKG_VERSION"),
        "commit": COMMIT,
        "dirty": DIRTY,
        "diff_hash": DIFF_HASH,
        "cargo_lock": LOCK_HASH,
        "numerics_version": crate::learner::NUMERICS_VERSION,
        "features": features(),
        // From Cargo.lock, at build time (build.rs).
        "burn": env!("OBSLEARN_BURN_VERSION"),
        "polars": env!("OBSLEARN_POLARS_VERSION"),
        "rerun": env!("OBSLEARN_RERUN_VERSION"),
        "cpu": cpu_model(),
        "gemm_kernels": gemm_kernels(),
        "host": hostname(),
        "command_line": command_line(),
    })
}

#[cfg(test)]
mod tests {
    /// The crate versions a manifest records are the ones Cargo.lock holds.
    #[test]
    fn crate_versions_come_from_the_lock() {
        let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock")).unwrap();
        let described = super::describe();
        for name in ["burn", "polars", "rerun"] {
            let entry = format!(
                "name = \"{name}\"\nversion = \"{}\"",
                described[name].as_str().unwrap()
            );
            assert!(lock.contains(&entry), "{name}: {}", described[name]);
        }
    }
}
