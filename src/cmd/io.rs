//! File and stream handling shared by the stages: `-` for standard input and output, inputs
//! read whole, and outputs written atomically (a temporary file beside the target, renamed
//! over it only when the stage succeeded), so a failed run never leaves a partial or
//! clobbered file behind.

use anyhow::{bail, Context, Result};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// An input read whole, with the name to use in messages and provenance.
pub struct Input {
    /// As the user named it (`-` for standard input).
    pub name: String,
    /// The bytes.
    pub bytes: Vec<u8>,
}

impl Input {
    /// The bytes as UTF-8 text, or an error naming the file.
    pub fn text(&self) -> Result<&str> {
        std::str::from_utf8(&self.bytes).with_context(|| format!("{}: not UTF-8 text", self.name))
    }
}

/// The largest gait CSV or RON artifact read, bytes (64 MiB): the shipped curves are a few KiB
/// and a long recorded time series a few MiB. A larger file is refused before it is read, so a
/// wrong or hostile file cannot exhaust memory. Sessions (MCAP) are not limited.
pub const MAX_ARTIFACT_BYTES: u64 = 64 << 20;

/// Reads a gait CSV or RON artifact (`-`: standard input) whole, refusing one larger than
/// [`MAX_ARTIFACT_BYTES`].
pub fn read_artifact(path: &Path) -> Result<Input> {
    let name = path.display().to_string();
    let too_big = |size: u64| {
        anyhow::anyhow!(
            "{name}: the file is {size} bytes; a gait CSV or RON artifact may be at most {} MiB \
             (is it the right file?)",
            MAX_ARTIFACT_BYTES >> 20
        )
    };
    if name == "-" {
        let mut bytes = Vec::new();
        std::io::stdin()
            .lock()
            .take(MAX_ARTIFACT_BYTES + 1)
            .read_to_end(&mut bytes)
            .context("reading standard input")?;
        if bytes.len() as u64 > MAX_ARTIFACT_BYTES {
            return Err(too_big(bytes.len() as u64).context("standard input"));
        }
        return Ok(Input { name, bytes });
    }
    if let Ok(meta) = std::fs::metadata(path) {
        if meta.is_file() && meta.len() > MAX_ARTIFACT_BYTES {
            return Err(too_big(meta.len()));
        }
    }
    read_input(path)
}

/// Reads `path` (`-`: standard input) whole.
pub fn read_input(path: &Path) -> Result<Input> {
    let name = path.display().to_string();
    let mut bytes = Vec::new();
    if name == "-" {
        std::io::stdin()
            .lock()
            .read_to_end(&mut bytes)
            .context("reading standard input")?;
    } else {
        if path.is_dir() {
            bail!("{name}: is a directory, expected a file");
        }
        bytes = std::fs::read(path).with_context(|| format!("{name}: cannot read"))?;
    }
    Ok(Input { name, bytes })
}

/// Where a stage's result goes: standard output, or a file replaced atomically on `commit`.
pub enum Output {
    /// `-` or no `-o`.
    Stdout,
    /// A temporary file in the target's directory, and the target.
    File(tempfile::NamedTempFile, PathBuf),
    /// An existing path that is not a regular file (`/dev/null`, a FIFO), opened for writing:
    /// written in place, since renaming a file over it would replace the device.
    Device(std::fs::File, PathBuf),
}

impl Output {
    /// Prepares the output before any work is done, so that an unwritable destination is
    /// reported at once. `inputs` are refused as destinations (writing over an input would
    /// destroy it).
    pub fn create(path: Option<&Path>, inputs: &[&Path]) -> Result<Self> {
        let path = match path {
            None => return Ok(Output::Stdout),
            Some(p) if p.as_os_str() == "-" => return Ok(Output::Stdout),
            Some(p) => p,
        };
        refuse_inputs(path, inputs)?;
        if path.is_dir() {
            bail!(
                "{}: is a directory, expected an output file name",
                path.display()
            );
        }
        if ccp::session::is_device(path) {
            let device = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .with_context(|| format!("{}: cannot write", path.display()))?;
            return Ok(Output::Device(device, path.to_path_buf()));
        }
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let tmp = tempfile::Builder::new()
            .prefix(".ccp-")
            .suffix(".tmp")
            .tempfile_in(&dir)
            .with_context(|| format!("{}: cannot write here", path.display()))?;
        Ok(Output::File(tmp, path.to_path_buf()))
    }

    /// Writes `bytes` and, for a file, syncs it and renames it over the target.
    pub fn commit(self, bytes: &[u8]) -> Result<()> {
        match self {
            Output::Stdout => {
                let mut out = std::io::stdout().lock();
                out.write_all(bytes)?;
                out.flush()?;
                Ok(())
            }
            Output::Device(mut device, path) => device
                .write_all(bytes)
                .and_then(|()| device.flush())
                .with_context(|| format!("{}: cannot write", path.display())),
            Output::File(mut tmp, path) => {
                let name = path.display().to_string();
                tmp.write_all(bytes)
                    .with_context(|| format!("{name}: cannot write"))?;
                tmp.as_file()
                    .sync_all()
                    .with_context(|| format!("{name}: cannot write"))?;
                tmp.persist(&path)
                    .map_err(|e| e.error)
                    .with_context(|| format!("{name}: cannot write"))?;
                Ok(())
            }
        }
    }
}

/// `file:line:col: message` for a message that starts with its position, else
/// `file: message`.
pub fn located(file: &str, message: impl std::fmt::Display) -> String {
    let message = message.to_string();
    match message.starts_with(|c: char| c.is_ascii_digit()) {
        true => format!("{file}:{message}"),
        false => format!("{file}: {message}"),
    }
}

/// Refuses `output` when it is one of `inputs` (writing over an input would destroy it).
pub fn refuse_inputs(output: &Path, inputs: &[&Path]) -> Result<()> {
    for input in inputs {
        if same_file(output, input) {
            bail!(
                "{}: the output is also an input; choose another output file",
                output.display()
            );
        }
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    if a.as_os_str() == "-" || b.as_os_str() == "-" {
        return false;
    }
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}
