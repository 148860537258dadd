//! Finding, provisioning and loading ONNX Runtime.
//!
//! `ort` is built with `load-dynamic`: the program opens `libonnxruntime.so.1.31.1` at run time.
//! `ort`'s own download cannot work here, so the library comes from the official PyPI wheel
//! `onnxruntime==1.31.1`, which ships it as `onnxruntime/capi/libonnxruntime.so.1.31.1`.
//!
//! The search order is:
//! 1. `ORT_DYLIB_PATH`, when set: it must name a loadable library, or the program stops with an
//!    error (an explicit setting is never silently replaced);
//! 2. next to the executable;
//! 3. the project-local cache, `.cache/onnxruntime-1.31.1/` in the source tree;
//! 4. the user cache, `$XDG_CACHE_HOME/autocbct/onnxruntime-1.31.1/` (or `~/.cache/...`).
//!
//! When none has it, [`locate_or_provision`] fetches the wheel with `pip download` (PyPI is a
//! package registry, the only kind of network this program uses), checks the library's SHA-256
//! against the pin below, and unpacks it into the project cache (or the user cache when the source
//! tree is not writable). `AUTOCBCT_NO_PROVISION=1` turns that off.
//!
//! `ort` panics when it cannot load the library, so everything here checks first and returns a
//! [`RuntimeError`] that says what is wrong and how to fix it.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The ONNX Runtime version the program is built and tested against.
pub const ORT_VERSION: &str = "1.31.1";
/// The library's file name inside the wheel.
pub const LIB_FILE: &str = "libonnxruntime.so.1.31.1";
const WHEEL_MEMBER: &str = "onnxruntime/capi/libonnxruntime.so.1.31.1";

/// SHA-256 of `libonnxruntime.so.1.31.1` in the official 1.31.1 wheels, per architecture.
const LIB_PINS: &[(&str, &str, &str)] = &[
    (
        "x86_64",
        "manylinux_2_28_x86_64",
        "fc44112fbe06d7d689c57e11d3862031f64711007e4ee020f8eed5185fd2c1d3",
    ),
    (
        "aarch64",
        "manylinux_2_28_aarch64",
        "8aa3b76b28c778a2b1dd660d34161adb1d508c9ccd04ff9dc80e26eca5df8467",
    ),
];

/// Where the library was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LibrarySource {
    /// From `ORT_DYLIB_PATH`.
    EnvVar,
    /// Next to the executable.
    NextToExecutable,
    /// In the project-local cache.
    ProjectCache,
    /// In the user's cache folder.
    UserCache,
    /// Just fetched from PyPI into a cache.
    Provisioned,
}

/// A library file and how it was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LibraryLocation {
    /// The library file.
    pub path: PathBuf,
    /// How it was found.
    pub source: LibrarySource,
}

/// What can go wrong finding or loading ONNX Runtime.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// `ORT_DYLIB_PATH` names something that is not a usable library.
    #[error(
        "ORT_DYLIB_PATH is set to {path}, but {problem}.\n  Fix: point ORT_DYLIB_PATH at {LIB_FILE} (ONNX Runtime {ORT_VERSION}), or unset it so that autocbct uses its own copy."
    )]
    EnvPathInvalid {
        /// The value of the variable.
        path: String,
        /// What is wrong with it.
        problem: String,
    },
    /// No library anywhere, and provisioning is off.
    #[error(
        "ONNX Runtime {ORT_VERSION} was not found (looked at: {looked}).\n  Fix: run `autocbct doctor` with network access to PyPI so it fetches the library, or set ORT_DYLIB_PATH to a copy of {LIB_FILE}."
    )]
    NotFound {
        /// The places searched.
        looked: String,
    },
    /// Fetching the wheel from PyPI failed.
    #[error(
        "could not fetch ONNX Runtime {ORT_VERSION} from PyPI: {reason}\n  Fix: make sure python3 with pip can reach PyPI, or download the wheel onnxruntime=={ORT_VERSION} yourself and set ORT_DYLIB_PATH to onnxruntime/capi/{LIB_FILE} inside it."
    )]
    Provision {
        /// What went wrong.
        reason: String,
    },
    /// The library exists but could not be loaded or is not the expected version.
    #[error("ONNX Runtime library {path} could not be used: {reason}")]
    Load {
        /// The library file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

fn project_cache_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(".cache")
        .join(format!("onnxruntime-{ORT_VERSION}"))
}

fn user_cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(
        base.join("autocbct")
            .join(format!("onnxruntime-{ORT_VERSION}")),
    )
}

/// Checks that a path is a regular file that starts like a shared library.
fn check_library_file(path: &Path) -> Result<(), String> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => "that file does not exist".to_owned(),
        _ => format!("it cannot be read ({e})"),
    })?;
    if !meta.is_file() {
        return Err("it is not a file".into());
    }
    let mut magic = [0u8; 4];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .map_err(|e| format!("it cannot be read ({e})"))?;
    if magic != *b"\x7fELF" {
        return Err("it is not a shared library (no ELF header)".into());
    }
    Ok(())
}

/// Finds the library without fetching anything.
pub fn locate() -> Result<LibraryLocation, RuntimeError> {
    if let Some(value) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        let path = PathBuf::from(&value);
        check_library_file(&path).map_err(|problem| RuntimeError::EnvPathInvalid {
            path: path.display().to_string(),
            problem,
        })?;
        return Ok(LibraryLocation {
            path,
            source: LibrarySource::EnvVar,
        });
    }
    let mut candidates = Vec::new();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        candidates.push((dir.join(LIB_FILE), LibrarySource::NextToExecutable));
    }
    candidates.push((
        project_cache_dir().join(LIB_FILE),
        LibrarySource::ProjectCache,
    ));
    if let Some(dir) = user_cache_dir() {
        candidates.push((dir.join(LIB_FILE), LibrarySource::UserCache));
    }
    for (path, source) in &candidates {
        if check_library_file(path).is_ok() {
            return Ok(LibraryLocation {
                path: path.clone(),
                source: source.clone(),
            });
        }
    }
    let looked = candidates
        .iter()
        .map(|(p, _)| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    Err(RuntimeError::NotFound { looked })
}

/// Finds the library, fetching it from PyPI when it is nowhere yet (unless
/// `AUTOCBCT_NO_PROVISION` is set). `progress` receives one line per step for the user.
pub fn locate_or_provision(progress: &dyn Fn(&str)) -> Result<LibraryLocation, RuntimeError> {
    match locate() {
        Err(RuntimeError::NotFound { looked }) => {
            if std::env::var_os("AUTOCBCT_NO_PROVISION").is_some_and(|v| !v.is_empty() && v != "0")
            {
                return Err(RuntimeError::NotFound { looked });
            }
            let path = provision(progress)?;
            Ok(LibraryLocation {
                path,
                source: LibrarySource::Provisioned,
            })
        }
        other => other,
    }
}

fn pin_for_this_machine() -> Result<(&'static str, &'static str), RuntimeError> {
    LIB_PINS
        .iter()
        .find(|(arch, _, _)| *arch == std::env::consts::ARCH)
        .map(|(_, platform, sha)| (*platform, *sha))
        .ok_or_else(|| RuntimeError::Provision {
            reason: format!(
                "no pinned ONNX Runtime build for this machine ({} {})",
                std::env::consts::OS,
                std::env::consts::ARCH
            ),
        })
}

/// The expected SHA-256 of the library on this machine's architecture, if pinned.
pub fn pinned_sha256() -> Option<&'static str> {
    pin_for_this_machine().ok().map(|(_, sha)| sha)
}

/// Fetches the wheel with pip, verifies and unpacks the library into a cache; returns its path.
pub fn provision(progress: &dyn Fn(&str)) -> Result<PathBuf, RuntimeError> {
    let fail = |reason: String| RuntimeError::Provision { reason };
    let (platform, sha) = pin_for_this_machine()?;
    let dir = [Some(project_cache_dir()), user_cache_dir()]
        .into_iter()
        .flatten()
        .find(|d| std::fs::create_dir_all(d).is_ok() && is_writable(d))
        .ok_or_else(|| fail("no writable cache folder".into()))?;
    let download = tempfile::Builder::new()
        .prefix(".wheel-")
        .tempdir_in(&dir)
        .map_err(|e| fail(format!("cannot make a folder in {}: {e}", dir.display())))?;
    progress(&format!(
        "Fetching ONNX Runtime {ORT_VERSION} from PyPI (onnxruntime=={ORT_VERSION}, {platform}) into {} ...",
        dir.display()
    ));
    let python = ["python3", "python"]
        .into_iter()
        .find(|p| {
            std::process::Command::new(p)
                .args(["-m", "pip", "--version"])
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .ok_or_else(|| fail("no python3 with pip on this machine".into()))?;
    let output = std::process::Command::new(python)
        .args([
            "-m",
            "pip",
            "download",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--only-binary=:all:",
            "--python-version",
            "3.12",
            "--platform",
            platform,
            "-d",
        ])
        .arg(download.path())
        .arg(format!("onnxruntime=={ORT_VERSION}"))
        .output()
        .map_err(|e| fail(format!("could not run pip: {e}")))?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        return Err(fail(format!("pip download failed: {last}")));
    }
    let wheel = std::fs::read_dir(download.path())
        .map_err(|e| fail(e.to_string()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "whl"))
        .ok_or_else(|| fail("pip reported success but left no wheel".into()))?;
    let partial = dir.join(format!("{LIB_FILE}.partial"));
    extract_member(&wheel, WHEEL_MEMBER, &partial)
        .map_err(|e| fail(format!("{}: {e}", wheel.display())))?;
    let found = crate::util::sha256_file(&partial).map_err(|e| fail(e.to_string()))?;
    if found != sha {
        std::fs::remove_file(&partial).ok();
        return Err(fail(format!(
            "the library in the wheel has SHA-256 {found}, expected {sha}; refusing to use it"
        )));
    }
    let dest = dir.join(LIB_FILE);
    std::fs::rename(&partial, &dest).map_err(|e| fail(e.to_string()))?;
    progress(&format!(
        "ONNX Runtime {ORT_VERSION} ready: {}",
        dest.display()
    ));
    Ok(dest)
}

fn is_writable(dir: &Path) -> bool {
    tempfile::tempfile_in(dir).is_ok()
}

fn extract_member(wheel: &Path, member: &str, dest: &Path) -> Result<(), String> {
    let file = std::fs::File::open(wheel).map_err(|e| e.to_string())?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| format!("not a valid wheel: {e}"))?;
    let mut entry = zip
        .by_name(member)
        .map_err(|_| format!("the wheel has no {member}"))?;
    let mut out = std::fs::File::create(dest).map_err(|e| e.to_string())?;
    std::io::copy(&mut entry, &mut out).map_err(|e| e.to_string())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::set_permissions(dest, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// A loaded ONNX Runtime: the environment sessions are built from.
#[derive(Clone)]
pub struct OrtRuntime {
    /// The `ort` environment.
    pub env: ort::environment::Environment,
    /// Where the library came from.
    pub location: LibraryLocation,
    /// The version the library reports (from its build info), e.g. "1.31.1".
    pub version: String,
}

impl std::fmt::Debug for OrtRuntime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtRuntime")
            .field("location", &self.location)
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

static RUNTIME: Mutex<Option<Arc<OrtRuntime>>> = Mutex::new(None);

/// Loads ONNX Runtime once per process (provisioning it when needed) and returns it.
pub fn runtime(progress: &dyn Fn(&str)) -> Result<Arc<OrtRuntime>, RuntimeError> {
    let mut guard = RUNTIME.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(rt) = guard.as_ref() {
        return Ok(rt.clone());
    }
    let location = locate_or_provision(progress)?;
    let load_err = |reason: String| RuntimeError::Load {
        path: location.path.clone(),
        reason,
    };
    let env = ort::init_from(&location.path)
        .map_err(|e| load_err(e.to_string()))?
        .with_name("autocbct")
        .build()
        .map_err(|e| load_err(e.to_string()))?;
    let version = library_version(&location.path).map_err(load_err)?;
    if !version.starts_with("1.31.") {
        log::warn!(
            "ONNX Runtime at {} reports version {version}; autocbct is tested with {ORT_VERSION}",
            location.path.display()
        );
    }
    let rt = Arc::new(OrtRuntime {
        env,
        location,
        version,
    });
    *guard = Some(rt.clone());
    Ok(rt)
}

/// Asks the library for its version (`OrtGetApiBase()->GetVersionString()`).
///
/// The library was already loaded by `ort`; opening it again only takes another reference.
pub fn library_version(path: &Path) -> Result<String, String> {
    // SAFETY: the file was checked to be a shared library, and loading ONNX Runtime runs no
    // initialisers with preconditions. `OrtGetApiBase` has this signature in every release
    // (onnxruntime_c_api.h), and `GetVersionString` returns a static NUL-terminated string.
    unsafe {
        let lib = libloading::Library::new(path).map_err(|e| e.to_string())?;
        let get_base: libloading::Symbol<
            '_,
            unsafe extern "C" fn() -> *const ort::sys::OrtApiBase,
        > = lib
            .get(b"OrtGetApiBase")
            .map_err(|_| "the library has no OrtGetApiBase: not ONNX Runtime".to_owned())?;
        let base = get_base();
        if base.is_null() {
            return Err("OrtGetApiBase returned null".into());
        }
        let s = ((*base).GetVersionString)();
        if s.is_null() {
            return Err("GetVersionString returned null".into());
        }
        Ok(std::ffi::CStr::from_ptr(s).to_string_lossy().into_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_text_file_is_not_a_library() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("lib.so");
        std::fs::write(&p, "hello").unwrap();
        assert!(check_library_file(&p).unwrap_err().contains("ELF"));
        assert!(
            check_library_file(&dir.path().join("missing"))
                .unwrap_err()
                .contains("does not exist")
        );
    }
}
