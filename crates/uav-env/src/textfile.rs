//! Reading the small text files a user hands the tools (configs, task files, plans): only
//! regular files (a FIFO would block forever, `/dev/zero` would fill the memory), only up
//! to a size limit (checked before reading and again while reading, for a file that grows),
//! and parse errors cut to a short excerpt (a 50 MB one-line file must not echo itself).

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// The largest config, task or plan file read (64 MiB: a plan of the paper's scale is
/// under 1 MB).
pub const MAX_TEXT_BYTES: u64 = 64 << 20;

/// The most characters of a parser's message kept in an error.
const MAX_MESSAGE_CHARS: usize = 600;

/// The text of the regular file `path`, at most `limit` bytes; `what` names it in errors.
pub fn read_bounded(path: &Path, what: &str, limit: u64) -> Result<String> {
    let bytes = read_bytes_bounded(path, what, limit)?;
    String::from_utf8(bytes).map_err(|e| Error::Parse {
        what: "file",
        path: path.display().to_string(),
        message: format!(
            "the {what} is not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    })
}

/// The bytes of the regular file `path`, at most `limit` of them (checked before reading
/// and again while reading, for a file that grows); `what` names it in errors.
pub fn read_bytes_bounded(path: &Path, what: &str, limit: u64) -> Result<Vec<u8>> {
    let (mut reader, len) = open_bounded(path, what, limit)?;
    let mut bytes = Vec::with_capacity(len as usize);
    reader.read_to_end(&mut bytes).map_err(|source| Error::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(bytes)
}

/// A reader over the regular file `path` and its size at opening, for a caller that
/// streams it (a hash) or reads a part of it (a header): the same checks as
/// [`read_bytes_bounded`] — only a regular file, at most `limit` bytes, checked before
/// reading — and a read past `limit` (a file that grows) fails naming `what`.
pub fn open_bounded(path: &Path, what: &str, limit: u64) -> Result<(BoundedReader, u64)> {
    let invalid = |message: String| Error::Parse {
        what: "file",
        path: path.display().to_string(),
        message,
    };
    let io = |source| Error::Io {
        path: path.display().to_string(),
        source,
    };
    // The path's type first: opening a FIFO would block until a writer comes.
    let meta = std::fs::metadata(path).map_err(io)?;
    let check = |meta: &std::fs::Metadata| {
        if !meta.is_file() {
            return Err(invalid(format!(
                "the {what} must be a regular file (this is {})",
                kind(&meta.file_type())
            )));
        }
        if meta.len() > limit {
            return Err(invalid(format!(
                "the {what} is {} bytes, over the limit of {limit}",
                meta.len()
            )));
        }
        Ok(meta.len())
    };
    check(&meta)?;
    let file = std::fs::File::open(path).map_err(io)?;
    // Again on the file opened (the path may have been replaced in between).
    let len = check(&file.metadata().map_err(io)?)?;
    Ok((
        BoundedReader {
            inner: file.take(limit.saturating_add(1)),
            read: 0,
            limit,
            what: what.to_string(),
        },
        len,
    ))
}

/// A file opened by [`open_bounded`]: reading more than its limit is an error naming the
/// file's kind.
#[derive(Debug)]
pub struct BoundedReader {
    inner: std::io::Take<std::fs::File>,
    read: u64,
    limit: u64,
    what: String,
}

impl Read for BoundedReader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        if self.read > self.limit {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "the {} grew past the limit of {} bytes while being read",
                    self.what, self.limit
                ),
            ));
        }
        Ok(n)
    }
}

/// Opens (creating it if needed) the lock file `path` for writing, never truncating it;
/// `what` names it in errors. Anything there that is not a regular file (a FIFO would
/// block the open, a device or a directory is no lock) is refused, naming `what`.
pub fn open_lock(path: &Path, what: &str) -> Result<std::fs::File> {
    let io = |source| Error::Io {
        path: path.display().to_string(),
        source,
    };
    let refuse = |meta: &std::fs::Metadata| Error::Parse {
        what: "file",
        path: path.display().to_string(),
        message: format!(
            "the {what} must be a regular file (this is {})",
            kind(&meta.file_type())
        ),
    };
    match std::fs::metadata(path) {
        Ok(meta) if !meta.is_file() => return Err(refuse(&meta)),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io(e)),
    }
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(refuse(&meta));
    }
    Ok(file)
}

/// What a non-regular file is, in words.
fn kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a directory"
    } else {
        "not a regular file"
    }
}

/// A parser's message cut to a short excerpt (a parser may quote a whole line of input).
pub fn short(message: impl Into<String>) -> String {
    let m: String = message.into();
    if m.chars().count() <= MAX_MESSAGE_CHARS {
        return m;
    }
    let head: String = m.chars().take(MAX_MESSAGE_CHARS).collect();
    format!("{head}… (message cut at {MAX_MESSAGE_CHARS} characters)")
}

/// `T` from JSON `text` whose top level must be an object (serde would otherwise read an
/// array positionally into a struct: `[5]` as a config with a 5 × 5 grid). A value that
/// does not fit is reported with its field path (`devices[2]: invalid value …`).
pub fn json_object<T: serde::de::DeserializeOwned>(text: &str) -> std::result::Result<T, String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        match non_finite_at(text, e.line(), e.column()) {
            Some(what) => short(format!("{what}; {e}")),
            None => short(e.to_string()),
        }
    })?;
    if !v.is_object() {
        let kind = match &v {
            serde_json::Value::Array(_) => "an array",
            serde_json::Value::String(_) => "a string",
            serde_json::Value::Number(_) => "a number",
            serde_json::Value::Bool(_) => "a boolean",
            serde_json::Value::Null => "null",
            serde_json::Value::Object(_) => unreachable!(),
        };
        return Err(format!(
            "the top level must be a JSON object {{…}}, not {kind}"
        ));
    }
    drop(v);
    let mut de = serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        short(format!("`{path}`: {}", e.into_inner()))
    })
}

/// Where a JSON parse error stops at `Infinity`, `-Infinity` or `NaN` (which JSON does not
/// have, though other languages write them so), what to tell the user: the field it is the
/// value of (the nearest `"key":` before it) and that a finite number is needed.
fn non_finite_at(text: &str, line: usize, column: usize) -> Option<String> {
    let line_start: usize = text
        .split_inclusive('\n')
        .take(line.saturating_sub(1))
        .map(str::len)
        .sum();
    // serde_json's column is 1-based and points at (or just after) the offending token.
    let at = line_start + column.saturating_sub(1);
    let from = text[..at.min(text.len())]
        .rfind([':', ',', '['])
        .map_or(0, |i| i + 1);
    let token = text[from..].trim_start();
    let word = ["-Infinity", "Infinity", "NaN"]
        .into_iter()
        .find(|w| token.starts_with(w))?;
    let before = &text[..from];
    let key = before.trim_end().strip_suffix(':').and_then(|b| {
        let b = b.trim_end().strip_suffix('"')?;
        let open = b.rfind('"')?;
        Some(b[open + 1..].to_string())
    });
    Some(match key {
        Some(k) => format!("`{k}` = {word}: JSON has no Infinity or NaN; write a finite number"),
        None => format!("{word}: JSON has no Infinity or NaN; write a finite number"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-finite literal, which JSON lacks, is named with its field.
    #[test]
    fn json_without_infinity_says_so_naming_the_field() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct S {
            cell_m: f64,
        }
        for (text, word) in [
            ("{\"cell_m\": Infinity}", "Infinity"),
            ("{\n  \"cell_m\":\n   -Infinity\n}", "-Infinity"),
            ("{\"cell_m\": NaN}", "NaN"),
        ] {
            let e = json_object::<S>(text).unwrap_err();
            assert!(
                e.contains(&format!("`cell_m` = {word}"))
                    && e.contains("JSON has no Infinity or NaN"),
                "{text}: {e}"
            );
        }
        let e = json_object::<S>("{\"cell_m\": x}").unwrap_err();
        assert!(!e.contains("Infinity"), "{e}");
    }

    #[test]
    fn only_regular_files_of_a_bounded_size_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("c.toml");
        std::fs::write(&f, "grid = 5\n").unwrap();
        assert_eq!(read_bounded(&f, "config", 100).unwrap(), "grid = 5\n");
        let e = read_bounded(&f, "config", 4).unwrap_err().to_string();
        assert!(e.contains("over the limit of 4"), "{e}");
        let e = read_bounded(dir.path(), "config", 100)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a directory"), "{e}");
        #[cfg(unix)]
        {
            let e = read_bounded(Path::new("/dev/zero"), "config", 100)
                .unwrap_err()
                .to_string();
            assert!(e.contains("a device"), "{e}");
            let fifo = dir.path().join("fifo");
            if std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .is_ok_and(|s| s.success())
            {
                // must return at once, not block on the FIFO
                let e = read_bounded(&fifo, "config", 100).unwrap_err().to_string();
                assert!(e.contains("a FIFO"), "{e}");
            }
        }
        std::fs::write(&f, [0xffu8, 0xfe]).unwrap();
        let e = read_bounded(&f, "config", 100).unwrap_err().to_string();
        assert!(e.contains("not UTF-8"), "{e}");
    }

    #[test]
    fn streamed_reads_and_locks_take_only_regular_files() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("data.bin");
        std::fs::write(&f, b"0123456789").unwrap();
        let (mut r, len) = open_bounded(&f, "dataset file", 10).unwrap();
        let mut head = [0u8; 4];
        r.read_exact(&mut head).unwrap();
        assert_eq!((&head, len), (b"0123", 10));
        let e = open_bounded(&f, "dataset file", 9).unwrap_err().to_string();
        assert!(
            e.contains("the dataset file is 10 bytes, over the limit of 9"),
            "{e}"
        );
        let e = open_bounded(dir.path(), "dataset file", 9)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the dataset file must be a regular file (this is a directory)"),
            "{e}"
        );
        let lock = dir.path().join("x.lock");
        drop(open_lock(&lock, "lock file of --out").unwrap());
        assert!(lock.is_file());
        std::fs::write(&lock, b"kept").unwrap();
        drop(open_lock(&lock, "lock file of --out").unwrap());
        assert_eq!(
            std::fs::read(&lock).unwrap(),
            b"kept",
            "a lock is never truncated"
        );
        let e = open_lock(dir.path(), "lock file of --out")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the lock file of --out must be a regular file"),
            "{e}"
        );
        #[cfg(unix)]
        {
            let fifo = dir.path().join("fifo");
            if std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .is_ok_and(|s| s.success())
            {
                // both must return at once, not block on the FIFO
                let e = open_bounded(&fifo, "dataset file", 9)
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("a FIFO"), "{e}");
                let e = open_lock(&fifo, "lock file of --out")
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("a FIFO"), "{e}");
            }
        }
    }

    #[test]
    fn json_must_be_an_object_and_messages_are_short() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct S {
            grid: u32,
        }
        assert!(json_object::<S>("{\"grid\": 5}").is_ok());
        let e = json_object::<S>("[5]").unwrap_err();
        assert!(e.contains("not an array"), "{e}");
        let e = json_object::<S>("{\"grid\": -1}").unwrap_err();
        assert!(e.starts_with("`grid`:"), "{e}");
        let long = format!("{{\"grid\": \"{}\"}}", "x".repeat(5000));
        let e = json_object::<S>(&long).unwrap_err();
        assert!(e.chars().count() < 700, "{} chars", e.chars().count());
    }
}
