//! Every file the project reads goes through the bounded reader
//! (`uav_env::textfile`: only a regular file, at most a size limit per kind, refusals naming
//! the flag, key or file). This scan of every crate's production source (`crates/*/src`,
//! `#[cfg(test)]` items and test modules left out) fails, naming file and line, on any
//! other way of opening or reading a file, outside the short allow-list below.

use std::path::{Path, PathBuf};

/// What opens or reads a file's contents, in code (comments and string literals removed).
const NEEDLES: [&str; 7] = [
    "File::open(",
    "File::options(",
    "fs::read(",
    "fs::read_to_string(",
    "fs::copy(",
    "OpenOptions::new(",
    "use std::fs::read",
];

/// The reads that may bypass the bounded reader: (file, text on the line, why).
const ALLOWED: [(&str, &str, &str); 5] = [
    (
        "crates/uav-env/src/textfile.rs",
        "std::fs::File::open(path)",
        "the bounded reader itself: opens only after checking the path's type and size",
    ),
    (
        "crates/uav-env/src/atomic.rs",
        "join(\"stat\")",
        "/proc/PID/stat: a kernel file, always regular and a few hundred bytes",
    ),
    (
        "crates/mcqr-exp/src/collect/memory.rs",
        "\"/proc/meminfo\"",
        "/proc/meminfo: a kernel file, always regular and a few KB",
    ),
    (
        "crates/mcqr-exp/src/collect/memory.rs",
        "\"/sys/fs/cgroup/memory.max\"",
        "the cgroup's memory.max: a kernel file of one line",
    ),
    (
        "crates/mcqr-exp/src/plan/estimate.rs",
        "\"/proc/cpuinfo\"",
        "/proc/cpuinfo: a kernel file, always regular (a few KB per core)",
    ),
];

/// The workspace's `crates/` directory.
fn crates_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("crates/")
        .to_path_buf()
}

/// The code of `text` line by line with comments, string and char literals blanked (their
/// characters replaced by spaces, so braces and needles inside them do not count).
fn code_lines(text: &str) -> Vec<String> {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    let mut block_depth = 0usize;
    while i < c.len() {
        let next = c.get(i + 1).copied().unwrap_or('\0');
        if block_depth > 0 {
            if c[i] == '*' && next == '/' {
                block_depth -= 1;
                out.push_str("  ");
                i += 2;
            } else if c[i] == '/' && next == '*' {
                block_depth += 1;
                out.push_str("  ");
                i += 2;
            } else {
                out.push(if c[i] == '\n' { '\n' } else { ' ' });
                i += 1;
            }
            continue;
        }
        match c[i] {
            '/' if next == '/' => {
                while i < c.len() && c[i] != '\n' {
                    out.push(' ');
                    i += 1;
                }
            }
            '/' if next == '*' => {
                block_depth = 1;
                out.push_str("  ");
                i += 2;
            }
            // raw strings: r"…", r#"…"#, br#"…"#
            'r' if (next == '"' || next == '#')
                && !(i > 0
                    && (c[i - 1].is_alphanumeric() || c[i - 1] == '_')
                    && c[i - 1] != 'b') =>
            {
                let mut j = i + 1;
                let mut hashes = 0;
                while j < c.len() && c[j] == '#' {
                    hashes += 1;
                    j += 1;
                }
                if j >= c.len() || c[j] != '"' {
                    out.push(c[i]);
                    i += 1;
                    continue;
                }
                out.push_str(&" ".repeat(j + 1 - i));
                i = j + 1;
                loop {
                    if i >= c.len() {
                        break;
                    }
                    if c[i] == '"' && (0..hashes).all(|k| c.get(i + 1 + k) == Some(&'#')) {
                        out.push_str(&" ".repeat(1 + hashes));
                        i += 1 + hashes;
                        break;
                    }
                    out.push(if c[i] == '\n' { '\n' } else { ' ' });
                    i += 1;
                }
            }
            '"' => {
                out.push(' ');
                i += 1;
                while i < c.len() && c[i] != '"' {
                    if c[i] == '\\' {
                        out.push(' ');
                        i += 1;
                    }
                    if i < c.len() {
                        out.push(if c[i] == '\n' { '\n' } else { ' ' });
                        i += 1;
                    }
                }
                out.push(' ');
                i += 1;
            }
            // a char literal ('x', '\n', '\u{7f}'), not a lifetime ('a)
            '\'' => {
                let end = if next == '\\' {
                    (i + 2..c.len().min(i + 12)).find(|&j| c[j] == '\'')
                } else {
                    (c.get(i + 2) == Some(&'\'')).then_some(i + 2)
                };
                match end {
                    Some(e) => {
                        out.push_str(&" ".repeat(e + 1 - i));
                        i = e + 1;
                    }
                    None => {
                        out.push('\'');
                        i += 1;
                    }
                }
            }
            ch => {
                out.push(ch);
                i += 1;
            }
        }
    }
    out.lines().map(str::to_string).collect()
}

/// Per line of `code`, whether it is production code: not inside a `#[cfg(test)]` item (a
/// `mod tests { … }`, a helper function). The names of `#[cfg(test)] mod NAME;`
/// declarations (test modules in their own files) go to `test_mods`.
fn production_lines(code: &[String], test_mods: &mut Vec<String>) -> Vec<bool> {
    let mut keep = vec![true; code.len()];
    let mut i = 0;
    while i < code.len() {
        let t = code[i].trim();
        if !(t.starts_with("#[cfg(test)]") || t.starts_with("#[cfg(all(test")) {
            i += 1;
            continue;
        }
        // The item the attribute applies to: up to its `;` (no body) or its closing brace.
        let mut depth = 0i64;
        let mut opened = false;
        let mut j = i;
        'item: while j < code.len() {
            let line = if j == i {
                // what follows the attribute on its own line
                code[j]
                    .trim()
                    .split_once(']')
                    .map_or("", |(_, r)| r)
                    .to_string()
            } else {
                code[j].clone()
            };
            for ch in line.chars() {
                match ch {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    // a field or a match arm: it ends at its comma (or the enclosing brace)
                    ',' if !opened && depth == 0 => break 'item,
                    ';' if !opened && depth == 0 => {
                        let decl = line.trim();
                        if let Some(name) = decl
                            .strip_prefix("pub(crate) mod ")
                            .or_else(|| decl.strip_prefix("pub mod "))
                            .or_else(|| decl.strip_prefix("mod "))
                        {
                            test_mods.push(name.trim_end_matches(';').trim().to_string());
                        }
                        break 'item;
                    }
                    _ => {}
                }
                if (opened && depth == 0) || depth < 0 {
                    break 'item;
                }
            }
            j += 1;
        }
        for k in keep.iter_mut().take(j.min(code.len() - 1) + 1).skip(i) {
            *k = false;
        }
        i = j + 1;
    }
    keep
}

/// The files of the module `name` declared in `file` (`name.rs` or `name/mod.rs`, beside
/// `file` when it is a `mod.rs`, `lib.rs` or `main.rs`, else in its own directory).
fn module_files(file: &Path, name: &str) -> [PathBuf; 2] {
    let dir = file.parent().expect("a directory");
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let base = if matches!(stem, "mod" | "lib" | "main") {
        dir.to_path_buf()
    } else {
        dir.join(stem)
    };
    [
        base.join(format!("{name}.rs")),
        base.join(name).join("mod.rs"),
    ]
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The reads of the production files of `crates`: (`crate/src/…:line`, the line).
fn unbounded_reads(crates: &Path) -> (Vec<String>, usize, Vec<&'static str>) {
    let mut files = Vec::new();
    let mut srcs: Vec<PathBuf> = std::fs::read_dir(crates)
        .unwrap()
        .map(|e| e.unwrap().path().join("src"))
        .filter(|p| p.is_dir())
        .collect();
    srcs.sort();
    for src in &srcs {
        rust_files(src, &mut files);
    }
    let texts: Vec<String> = files
        .iter()
        .map(|f| std::fs::read_to_string(f).unwrap())
        .collect();
    // Files that are test modules of another file are left out whole.
    let mut test_files = Vec::new();
    let mut lines_of = Vec::new();
    for (f, text) in files.iter().zip(&texts) {
        let code = code_lines(text);
        let mut mods = Vec::new();
        let keep = production_lines(&code, &mut mods);
        for m in mods {
            test_files.extend(module_files(f, &m));
        }
        lines_of.push((code, keep));
    }
    let mut found = Vec::new();
    let mut used = vec![false; ALLOWED.len()];
    let mut scanned = 0;
    for ((f, text), (code, keep)) in files.iter().zip(&texts).zip(&lines_of) {
        if test_files.contains(f) {
            continue;
        }
        scanned += 1;
        let rel = f
            .strip_prefix(crates.parent().unwrap())
            .unwrap()
            .display()
            .to_string();
        let raw: Vec<&str> = text.lines().collect();
        for (n, line) in code.iter().enumerate() {
            if !keep[n] || !NEEDLES.iter().any(|k| line.contains(k)) {
                continue;
            }
            // An open for writing only (a lock, an append) reads nothing: allowed when its
            // options, up to `.open(`, set write or append and not read.
            if line.contains("OpenOptions::new(") {
                let opts: String = code[n..code.len().min(n + 12)]
                    .iter()
                    .take_while(|l| !l.contains(".open("))
                    .chain(code[n..].iter().find(|l| l.contains(".open(")))
                    .cloned()
                    .collect();
                let writes = opts.contains(".write(true)") || opts.contains(".append(true)");
                if writes && !opts.contains(".read(true)") {
                    continue;
                }
            }
            let raw_line = raw.get(n).copied().unwrap_or("");
            if let Some(k) = ALLOWED
                .iter()
                .position(|(file, needle, _)| rel == *file && raw_line.contains(needle))
            {
                used[k] = true;
                continue;
            }
            found.push(format!("{rel}:{}: {}", n + 1, raw_line.trim()));
        }
    }
    let stale = ALLOWED
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|((f, needle, _), _)| if needle.is_empty() { *f } else { *needle })
        .collect();
    (found, scanned, stale)
}

#[test]
fn no_production_read_bypasses_the_bounded_reader() {
    let (found, scanned, stale) = unbounded_reads(&crates_dir());
    assert!(scanned > 50, "only {scanned} source files found");
    assert!(
        found.is_empty(),
        "{} file read(s) bypass uav_env::textfile (read_bounded / read_bytes_bounded / \
         open_bounded / open_lock: only regular files, a size limit per kind, errors naming \
         the flag or key), or add them to ALLOWED with the reason:\n  {}",
        found.len(),
        found.join("\n  ")
    );
    assert!(
        stale.is_empty(),
        "allow-list entries that match no read any more (remove them): {stale:?}"
    );
    eprintln!("bounded reads: {scanned} production source files, every read bounded");
}

/// The scan itself: it sees reads in code, not in comments, strings or test modules.
#[test]
fn the_scan_finds_reads_in_code_only() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("crates/demo/src");
    std::fs::create_dir_all(src.join("inner")).unwrap();
    std::fs::write(
        src.join("lib.rs"),
        r##"//! Docs may say std::fs::read(path) freely.
mod inner;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod more;
pub fn bad() -> Vec<u8> {
    let _s = "File::open( in a string, { unbalanced";
    let _c = '{';
    let _r = r#"fs::read_to_string(" raw"#;
    std::fs::read("x").unwrap() // line 11
}
pub fn lock() {
    let _f = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .open("l");
}
pub fn sneaky() {
    let _f = std::fs::OpenOptions::new().read(true).open("r"); // line 20
}
#[cfg(test)]
fn helper() {
    let _ = std::fs::read_to_string("fine in a test helper");
}
/* std::fs::File::open("in a block comment") */
pub fn after<'a>(x: &'a str) -> &'a str {
    let _ = std::fs::File::open(x); // line 28
    x
}
"##,
    )
    .unwrap();
    std::fs::write(src.join("tests.rs"), "fn t() { std::fs::read(\"t\"); }\n").unwrap();
    std::fs::create_dir_all(src.join("more")).unwrap();
    std::fs::write(
        src.join("more/mod.rs"),
        "fn t() { std::fs::read(\"t\"); }\n",
    )
    .unwrap();
    std::fs::write(
        src.join("inner.rs"),
        "pub fn f() {}\n#[cfg(test)]\nmod tests {\n    fn t() { let _ = std::fs::read(\"t\"); }\n}\npub fn g() { let _ = std::fs::copy(\"a\", \"b\"); }\n",
    )
    .unwrap();
    let (found, scanned, _) = unbounded_reads(&dir.path().join("crates"));
    assert_eq!(scanned, 2, "{found:?}");
    let at: Vec<&str> = found
        .iter()
        .map(|f| f.split(": ").next().unwrap())
        .collect();
    assert_eq!(
        at,
        [
            "crates/demo/src/inner.rs:6",
            "crates/demo/src/lib.rs:11",
            "crates/demo/src/lib.rs:20",
            "crates/demo/src/lib.rs:28",
        ],
        "{found:#?}"
    );
}
