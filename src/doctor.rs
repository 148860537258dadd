//! `autocbct doctor`: what the program finds on this machine. ONNX Runtime (version, path and a
//! numeric self-check), the wgpu adapters, and the models and assets shipped with their sizes and
//! checksums.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::ml::runtime::{self, RuntimeError};
use crate::ml::{InferenceBackend as _, ort_backend::OrtBackend, selftest};

/// The folder holding the shipped models and data.
pub fn assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// The folder holding the C-arm and table descriptions.
pub fn cad_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("cad")
}

/// One wgpu adapter.
#[derive(Clone, Debug)]
pub struct AdapterInfo {
    /// The adapter's name (e.g. "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub name: String,
    /// The backend (Vulkan, Gl, ...).
    pub backend: String,
    /// The device type (Cpu, DiscreteGpu, ...).
    pub device_type: String,
}

/// Lists the wgpu adapters this machine offers (the backends in `WGPU_BACKEND`, or all).
pub fn wgpu_adapters() -> Vec<AdapterInfo> {
    use eframe::wgpu;
    let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    pollster::block_on(instance.enumerate_adapters(backends))
        .into_iter()
        .map(|a| {
            let info = a.get_info();
            AdapterInfo {
                name: info.name,
                backend: format!("{:?}", info.backend),
                device_type: format!("{:?}", info.device_type),
            }
        })
        .collect()
}

/// Runs ONNX Runtime's part of the checks; returns the report lines or the error.
pub fn check_onnx_runtime(progress: &dyn Fn(&str)) -> Result<Vec<String>, RuntimeError> {
    let rt = runtime::runtime(progress)?;
    let mut lines = vec![
        format!("ONNX Runtime {} ({:?})", rt.version, rt.location.source),
        format!("  library: {}", rt.location.path.display()),
    ];
    let backend = OrtBackend::new(rt.clone(), 1);
    match selftest::run(&backend) {
        Ok(t) if t.passed() => lines.push(format!(
            "  self-check: passed (tiny model: got {:?}, expected {:?}, max diff {:.1e})",
            t.got, t.expected, t.max_abs_diff
        )),
        Ok(t) => lines.push(format!(
            "  self-check: FAILED (got {:?}, expected {:?})",
            t.got, t.expected
        )),
        Err(e) => lines.push(format!("  self-check: FAILED ({e})")),
    }
    if let (Some(pin), Ok(found)) = (
        runtime::pinned_sha256(),
        crate::util::sha256_file(&rt.location.path),
    ) {
        lines.push(if pin == found {
            "  checksum: matches the official 1.31.1 wheel".to_owned()
        } else {
            format!("  checksum: {found} (not the official 1.31.1 build for this machine)")
        });
    }
    lines.push(format!("  backend: {}", backend.describe()));
    Ok(lines)
}

/// Files under a folder with size and SHA-256, for the report.
pub fn list_files(dir: &Path) -> Vec<(PathBuf, u64, String)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Ok(meta) = e.metadata() {
                let sha =
                    crate::util::sha256_file(&p).unwrap_or_else(|e| format!("unreadable: {e}"));
                out.push((p, meta.len(), sha));
            }
        }
    }
    out.sort();
    out
}

/// The asset part of the report.
pub fn assets_report() -> String {
    let mut s = String::new();
    for dir in [assets_dir(), cad_dir()] {
        let files = list_files(&dir);
        writeln!(s, "{} ({} files)", dir.display(), files.len()).ok();
        for (p, size, sha) in files {
            let rel = p.strip_prefix(&dir).unwrap_or(&p);
            writeln!(
                s,
                "  {:<48} {:>10}  sha256 {}",
                rel.display(),
                crate::util::human_bytes(size),
                &sha[..sha.len().min(16)]
            )
            .ok();
        }
    }
    s
}
