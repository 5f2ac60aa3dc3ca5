//! The repository stands on its own: no tracked text file refers to a path outside it.
//!
//! Every file `git ls-files` lists is read (files holding a NUL byte count as binary and are
//! skipped), and a line fails when it names
//!
//! - the sibling folder `shared` one level up (a `..` + `/` + `shared` path), wherever it appears;
//! - an absolute path into the machine's work folder (`/` + `work` + `/`);
//! - any other relative path that climbs with `..` + `/` and then names something, unless it
//!   resolves, from the file's own folder or one of its parents up to the repository root, to a
//!   tracked file or folder, or to one that exists in the working tree (a file not added yet),
//!   without climbing above the root (so `bins/Cargo.toml`'s paths into `tests/` and `lib/`, or
//!   `include_str!` of `data/materials/`, pass).
//!
//! The patterns are built from pieces, so this file does not match itself. Without git, or outside
//! a git checkout, the test prints a note and passes; when git works, any hit fails it, naming the
//! file and the line.

mod common;

use common::repo_root;
use std::collections::HashSet;
use std::path::{Component, Path, PathBuf};
use std::process::Command;

/// `..` followed by `/`.
const UP: &str = concat!(".", "./");
/// The sibling folder that must never be referred to.
const SHARED: &str = concat!(".", "./", "shared");
/// The machine's work folder.
const WORK: &str = concat!("/", "work", "/");

/// Relative paths that look like references but are not, with the reason. Keep this short.
const NOT_REFERENCES: &[(&str, &str, &str)] = &[(
    "lib/src/evaluation/summary.rs",
    concat!(".", "./b/img/x.png"),
    "a unit test's expected relative link between two made-up absolute paths",
)];

/// Characters that can be part of a path token.
fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || "_.-/+~@%".contains(c)
}

/// One finding: the line (from 1) and what is wrong.
#[derive(Debug, PartialEq)]
struct Hit {
    line: usize,
    what: String,
}

/// The tracked files, and every folder that holds one, relative to the root; and the root of the
/// working tree, where paths that are not tracked (yet) may exist too.
struct Tracked {
    paths: HashSet<PathBuf>,
    root: Option<PathBuf>,
}

impl Tracked {
    fn new(files: &[PathBuf], root: Option<PathBuf>) -> Self {
        let mut paths = HashSet::new();
        for f in files {
            let mut p = f.clone();
            paths.insert(p.clone());
            while p.pop() && !p.as_os_str().is_empty() {
                paths.insert(p.clone());
            }
        }
        Tracked { paths, root }
    }

    /// Whether `rel`, read relative to the folder `file_dir` or one of its parents, names a
    /// tracked path, or one in the working tree, without climbing above the root.
    fn resolves(&self, file_dir: &Path, rel: &str) -> bool {
        let mut base = file_dir.to_path_buf();
        loop {
            if let Some(p) = normalise(&base.join(rel))
                && !p.as_os_str().is_empty()
                && (self.paths.contains(&p) || self.root.as_ref().is_some_and(|r| r.join(&p).exists()))
            {
                return true;
            }
            if !base.pop() {
                return false;
            }
        }
    }
}

/// `path` with `.` and `..` folded, or None if it climbs above its start.
fn normalise(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::Normal(name) => out.push(name),
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(out)
}

/// The findings in the text of tracked file `file` (relative to the root).
fn scan(file: &Path, text: &str, tracked: &Tracked) -> Vec<Hit> {
    let dir = file.parent().unwrap_or(Path::new(""));
    let name = file.to_string_lossy().replace('\\', "/");
    let mut hits = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut report = |what: String| hits.push(Hit { line: i + 1, what });
        if line.contains(SHARED) {
            report(format!("refers to {SHARED}, a folder outside the repository"));
        }
        for (at, _) in line.match_indices(WORK) {
            if !line[..at].chars().next_back().is_some_and(is_path_char) {
                report(format!("absolute path into {WORK}"));
            }
        }
        for token in line.split(|c: char| !is_path_char(c)) {
            let token = token.trim_end_matches(['.', '-']);
            if !token.contains(UP) || token.starts_with('/') || token.contains(SHARED) {
                continue;
            }
            let rest = token.trim_start_matches(['.', '/']);
            if !rest.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '_') {
                continue; // climbs only, names nothing
            }
            if NOT_REFERENCES.iter().any(|&(f, t, _)| f == name && t == token) {
                continue;
            }
            if !tracked.resolves(dir, token) {
                report(format!("relative path {token} leaves the repository or names nothing in it"));
            }
        }
    }
    hits
}

/// The tracked files, or None (with a note) where git or the checkout is not available.
fn tracked_files(root: &Path) -> Option<Vec<PathBuf>> {
    if !root.join(".git").exists() {
        eprintln!("note: {} has no .git; the standalone check is skipped", root.display());
        return None;
    }
    let out = match Command::new("git").arg("-C").arg(root).args(["ls-files", "-z"]).output() {
        Ok(out) => out,
        Err(e) => {
            eprintln!("note: git cannot be run ({e}); the standalone check is skipped");
            return None;
        }
    };
    if !out.status.success() {
        eprintln!(
            "note: git ls-files failed ({}); the standalone check is skipped",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        return None;
    }
    let list = String::from_utf8(out.stdout).expect("git ls-files prints UTF-8 paths here");
    Some(list.split('\0').filter(|p| !p.is_empty()).map(PathBuf::from).collect())
}

#[test]
fn no_tracked_file_refers_outside_the_repository() {
    let root = repo_root();
    let Some(files) = tracked_files(&root) else { return };
    assert!(!files.is_empty(), "git ls-files listed no files in {}", root.display());
    let tracked = Tracked::new(&files, Some(root.clone()));
    let mut problems = Vec::new();
    let mut scanned = 0;
    for file in &files {
        let bytes = match std::fs::read(root.join(file)) {
            Ok(bytes) => bytes,
            // Deleted in the working tree but still in the index: nothing to check.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => panic!("cannot read {}: {e}", file.display()),
        };
        if bytes.contains(&0) {
            continue;
        }
        scanned += 1;
        let text = String::from_utf8_lossy(&bytes);
        for hit in scan(file, &text, &tracked) {
            let line = text.lines().nth(hit.line - 1).unwrap_or("").trim();
            let shown: String = line.chars().take(160).collect();
            problems.push(format!("{}:{}: {}\n    {shown}", file.display(), hit.line, hit.what));
        }
    }
    eprintln!("scanned {scanned} tracked text files of {}", files.len());
    assert!(
        problems.is_empty(),
        "{} reference(s) to paths outside the repository:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

/// The scanner itself, on made-up lines (built from pieces like the patterns).
#[test]
fn the_scanner_finds_paths_that_leave_and_passes_those_that_stay() {
    let files: Vec<PathBuf> =
        ["bins/Cargo.toml", "tests/formats.rs", "lib/src/materials.rs", "data/materials/t.json", "docs/a.md"]
            .iter()
            .map(PathBuf::from)
            .collect();
    let tracked = Tracked::new(&files, None);
    let hits = |file: &str, line: String| scan(Path::new(file), &line, &tracked);

    // Paths that stay inside.
    assert_eq!(hits("bins/Cargo.toml", format!("path = \"{UP}tests/formats.rs\"")), vec![]);
    assert_eq!(hits("bins/Cargo.toml", format!("printvol = {{ path = \"{UP}lib\" }}")), vec![]);
    assert_eq!(hits("lib/src/materials.rs", format!("include_str!(\"{UP}{UP}data/materials/t.json\")")), vec![]);
    assert_eq!(hits("docs/a.md", format!("see [the code]({UP}lib/src/materials.rs).")), vec![]);
    assert_eq!(hits("docs/a.md", format!("climbing alone, `{UP}` or {UP}{UP}, names nothing")), vec![]);
    assert_eq!(hits("docs/a.md", format!("a URL https://example.org{WORK}x is not a local path")), vec![]);

    // Paths that leave.
    assert_eq!(hits("README.md", format!("the contract is `{SHARED}/docs/x.md`.")).len(), 1);
    assert_eq!(hits("tests/formats.rs", format!("repo_root().join(\"{SHARED}/data/a.png\")")).len(), 1);
    assert_eq!(hits("Makefile", format!("# see {UP}other/file.md")).len(), 1);
    assert_eq!(hits("docs/a.md", format!("[x]({UP}{UP}outside.md)")).len(), 1);
    assert_eq!(hits("docs/a.md", format!("[x]({UP}missing.md)")).len(), 1);
    assert_eq!(hits("README.md", format!("data lives in {WORK}main/data")).len(), 1);
    let found = hits("docs/a.md", format!("one\ntwo {UP}{UP}x\nthree"));
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].line, 2);

    // A file in the working tree that is not tracked yet counts as inside; a missing one does not.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("tests")).unwrap();
    std::fs::write(dir.path().join("tests/new.rs"), "").unwrap();
    let tracked = Tracked::new(&files, Some(dir.path().to_path_buf()));
    let line = |name: &str| format!("path = \"{UP}tests/{name}\"");
    assert_eq!(scan(Path::new("bins/Cargo.toml"), &line("new.rs"), &tracked), vec![]);
    assert_eq!(scan(Path::new("bins/Cargo.toml"), &line("absent.rs"), &tracked).len(), 1);
}
