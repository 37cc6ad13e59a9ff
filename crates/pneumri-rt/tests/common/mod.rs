//! What the comedi-backend tests share: the stand-in comedilib
//! (tests/stand_in_comedi.c, a simulated Sensoray 626), compiled once per test binary.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The stand-in library, built as `file_name` in the target's temporary
/// directory: each test binary its own file, since they may build in parallel.
pub fn stand_in_comedi(file_name: &str) -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/stand_in_comedi.c");
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(file_name);
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let status = Command::new(&cc)
            .args(["-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-o"])
            .arg(&out)
            .arg(&src)
            .arg("-lm")
            .status()
            .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}` (set CC) to build the stand-in comedilib: {e}"));
        assert!(status.success(), "compiling {} failed", src.display());
        out
    })
}
