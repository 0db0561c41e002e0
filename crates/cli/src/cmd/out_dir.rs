//! The folders gallop writes (`--out`, `--keep-capture`, `--keep`): never half-written, never
//! someone else's.
//!
//! A command writes into a temporary folder beside the one asked for (same parent, so the
//! final rename stays on one file system): `.NAME.gallop-tmp-PID`. Only when everything is
//! written is it renamed into place, so an interrupted or failed run leaves the previous
//! content as it was and nothing that blocks the re-run, and a replaced folder keeps nothing
//! of the run before (no stale overlays). Every folder gallop makes holds a marker,
//! [`MARKER`], naming the command, the version and the entries gallop wrote; a folder is
//! replaced only when it holds that marker and nothing gallop did not write. Any other
//! non-empty folder (`--out .`, a home folder, a folder of the user's files) is refused, even
//! with `--force`. Temporary folders are registered with [`crate::cleanup`], so SIGINT and
//! SIGTERM remove them too.

use crate::cleanup::{self, Registered};
use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use std::ffi::OsString;
use std::path::{Component, Path, PathBuf};

/// The marker file in every folder gallop writes.
pub const MARKER: &str = ".gallop-output";

/// What the marker says (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// Always `gallop-output/1`: tells the marker from any other file of that name.
    pub format: String,
    /// The command that wrote the folder, e.g. `measure`, `demo`, `demo --keep-capture`.
    pub kind: String,
    /// gallop's version.
    pub version: String,
    /// The command line.
    pub command: Vec<String>,
    /// The top-level entries gallop wrote (the marker excepted): the only ones `--force`
    /// may delete.
    pub entries: Vec<String>,
}

const MARKER_FORMAT: &str = "gallop-output/1";

/// Which earlier folder a command may replace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Replace {
    /// Only a missing or empty folder is written (no `--force`).
    Nothing,
    /// Any folder gallop wrote (`--force`).
    AnyGallop,
    /// A folder written by the same kind of command (`demo` re-run into `./gallop-demo`).
    SameKind,
}

impl Replace {
    /// [`Replace::AnyGallop`] with `--force`, else [`Replace::Nothing`].
    pub fn force(force: bool) -> Self {
        if force {
            Replace::AnyGallop
        } else {
            Replace::Nothing
        }
    }
}

/// What an output folder is asked for.
#[derive(Debug, Clone)]
pub struct Request<'a> {
    /// The option it came from, for the messages (`--out`, `--keep-capture`).
    pub option: &'static str,
    /// The folder as given.
    pub path: &'a Path,
    /// The command that writes it, for the marker and the messages (`measure`, `demo`,
    /// `demo --keep-capture`, ...).
    pub kind: &'static str,
    /// Which earlier folder may be replaced.
    pub replace: Replace,
    /// Folders the output must neither be, lie in, nor contain: what the command reads
    /// (the capture), each with what to call it.
    pub keep_clear_of: Vec<(&'static str, &'a Path)>,
}

/// An output folder being written: write into [`OutDir::path`], then [`OutDir::commit`].
/// Dropped without a commit (an error, a panic), it removes its temporary folder.
#[derive(Debug)]
pub struct OutDir {
    option: &'static str,
    shown: PathBuf,
    target: PathBuf,
    kind: &'static str,
    replace: Replace,
    tmp: Registered,
    committed: bool,
}

/// What is at the target path now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Existing {
    Absent,
    Empty,
    /// A folder gallop wrote and may replace.
    Gallop,
}

impl OutDir {
    /// Checks that `req.path` may be written and makes its temporary folder, marker included.
    pub fn create(req: &Request<'_>) -> anyhow::Result<Self> {
        let (option, shown) = (req.option, req.path);
        let target = resolve(shown)?;
        if let Ok(cwd) = std::env::current_dir().and_then(|d| d.canonicalize()) {
            if cwd.starts_with(&target) {
                bail!(
                    "{option} {}: is the current folder{}; gallop writes a new folder and \
                     renames it into place, which it cannot do to the folder you are in: name a \
                     folder of its own, e.g. {option} gallop-out",
                    shown.display(),
                    if cwd == target { "" } else { " or holds it" }
                );
            }
        }
        for (what, input) in &req.keep_clear_of {
            check_clear(option, shown, &target, what, input)?;
        }
        check_replaceable(option, shown, &target, req.kind, req.replace)?;
        let (parent, name) = split(&target)?;
        std::fs::create_dir_all(&parent).with_context(|| {
            format!(
                "{option} {}: cannot create {}",
                shown.display(),
                parent.display()
            )
        })?;
        remove_stale(&parent, &name);
        let tmp = sibling(&parent, &name, "tmp");
        let guard = cleanup::register(&tmp);
        if std::fs::symlink_metadata(&tmp).is_ok() {
            // Left by an earlier process with our PID that was killed (SIGKILL): ours to reuse.
            cleanup::remove(&tmp);
        }
        std::fs::create_dir(&tmp).with_context(|| {
            format!(
                "{option} {}: cannot create the temporary folder {}",
                shown.display(),
                tmp.display()
            )
        })?;
        let dir = OutDir {
            option,
            shown: shown.to_path_buf(),
            target,
            kind: req.kind,
            replace: req.replace,
            tmp: guard,
            committed: false,
        };
        // Marked from the start, so a folder left by a killed run is known to be gallop's.
        dir.write_marker(Vec::new())?;
        Ok(dir)
    }

    /// The temporary folder to write into.
    pub fn path(&self) -> &Path {
        self.tmp.path()
    }

    fn write_marker(&self, entries: Vec<String>) -> anyhow::Result<()> {
        let marker = Marker {
            format: MARKER_FORMAT.into(),
            kind: self.kind.into(),
            version: env!("CARGO_PKG_VERSION").into(),
            command: std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect(),
            entries,
        };
        let p = self.path().join(MARKER);
        std::fs::write(&p, serde_json::to_string_pretty(&marker)? + "\n")
            .with_context(|| format!("cannot write {}", p.display()))
    }

    /// Renames the finished output into place, replacing the earlier folder there (checked
    /// again: its content may have changed during the run). Returns the folder's path as
    /// given.
    pub fn commit(mut self) -> anyhow::Result<PathBuf> {
        let mut entries = Vec::new();
        for e in std::fs::read_dir(self.path())
            .with_context(|| format!("cannot list {}", self.path().display()))?
        {
            let name = e?.file_name().to_string_lossy().into_owned();
            if name != MARKER {
                entries.push(name);
            }
        }
        entries.sort();
        self.write_marker(entries)?;
        let (parent, name) = split(&self.target)?;
        let old = sibling(&parent, &name, "old");
        // Registered before the swap: a signal after it removes the replaced folder.
        let old_guard = cleanup::register(&old);
        let (option, shown, target, tmp) =
            (self.option, &self.shown, &self.target, self.tmp.path());
        let replaced = cleanup::exclusive(|| -> anyhow::Result<bool> {
            let existing = check_replaceable(option, shown, target, self.kind, self.replace)?;
            let cannot = |e: std::io::Error| {
                anyhow::anyhow!(
                    "{option} {}: cannot rename {} into place: {e}",
                    shown.display(),
                    tmp.display()
                )
            };
            match existing {
                Existing::Absent => std::fs::rename(tmp, target).map_err(cannot)?,
                // rename(2) replaces an empty folder.
                Existing::Empty => std::fs::rename(tmp, target).map_err(cannot)?,
                Existing::Gallop => {
                    std::fs::rename(target, &old).map_err(cannot)?;
                    if let Err(e) = std::fs::rename(tmp, target) {
                        let _ = std::fs::rename(&old, target);
                        return Err(cannot(e));
                    }
                    return Ok(true);
                }
            }
            Ok(false)
        });
        // From here on the output is not removed: in place, or (the rename failed, the folder
        // changed during the run) left where it is and named, since it took the whole run.
        self.committed = true;
        let replaced = replaced.map_err(|e| {
            anyhow::anyhow!(
                "{e:#}; the finished output is kept in {}",
                self.tmp.path().display()
            )
        })?;
        if replaced {
            cleanup::remove(&old);
        }
        drop(old_guard);
        Ok(self.shown.clone())
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if !self.committed {
            cleanup::remove(self.tmp.path());
        }
    }
}

/// A working folder for a command's intermediate files (demo's simulated capture, bench
/// measure's captures and outputs): the folder the user asked to keep, written like any
/// output (an [`OutDir`], renamed into place by [`Scratch::commit`]), or a temporary folder
/// removed when the scratch is dropped, and on SIGINT and SIGTERM.
pub struct Scratch {
    path: PathBuf,
    kept: Option<OutDir>,
    // Declared in drop order: the folder is removed while it is still registered, so a
    // signal during the removal finishes it rather than leaving it.
    _temp: Option<tempfile::TempDir>,
    _registered: Option<Registered>,
}

impl Scratch {
    /// `keep`'s folder (asked for by `option`, marked as written by `kind`, replacing only
    /// its own earlier content) or, without one, a new temporary folder named `prefix...`.
    pub fn new(
        keep: Option<&Path>,
        option: &'static str,
        kind: &'static str,
        prefix: &str,
    ) -> anyhow::Result<Self> {
        Ok(match keep {
            Some(dir) => {
                let k = OutDir::create(&Request {
                    option,
                    path: dir,
                    kind,
                    replace: Replace::SameKind,
                    keep_clear_of: Vec::new(),
                })?;
                Scratch {
                    path: k.path().to_path_buf(),
                    kept: Some(k),
                    _temp: None,
                    _registered: None,
                }
            }
            None => {
                let temp = tempfile::Builder::new()
                    .prefix(prefix)
                    .tempdir()
                    .context("cannot create a temporary folder")?;
                Scratch {
                    path: temp.path().to_path_buf(),
                    kept: None,
                    _registered: Some(cleanup::register(temp.path())),
                    _temp: Some(temp),
                }
            }
        })
    }

    /// Where to write now.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Puts a kept folder in place and returns where it now is; a temporary folder stays
    /// where it is (and is still removed on drop).
    pub fn commit(&mut self) -> anyhow::Result<PathBuf> {
        if let Some(k) = self.kept.take() {
            self.path = k.commit()?;
        }
        Ok(self.path.clone())
    }
}

/// Writes a file by writing a temporary file beside it and renaming it into place, so an
/// interrupted or failed write leaves the earlier file whole (`eval --json`).
pub fn write_file_atomic(option: &str, path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if path.is_dir() {
        bail!(
            "{option} {}: is a folder; give a file name, e.g. {option} eval.json",
            path.display()
        );
    }
    let target = resolve(path)?;
    let (parent, name) = split(&target)?;
    let tmp = sibling(&parent, &name, "tmp");
    let _guard = cleanup::register(&tmp);
    let written = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, &target));
    if let Err(e) = written {
        cleanup::remove(&tmp);
        bail!("{option} {}: cannot write it: {e}", path.display());
    }
    Ok(())
}

/// `path` made absolute: its longest existing prefix canonicalised (symbolic links followed,
/// so `--out link` writes where the link points), the rest normalised without touching the
/// disk.
fn resolve(path: &Path) -> anyhow::Result<PathBuf> {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .context("cannot read the current folder")?
            .join(path)
    };
    let mut base = PathBuf::new();
    let mut rest: Vec<OsString> = Vec::new();
    for c in abs.components() {
        match c {
            Component::Prefix(_) | Component::RootDir => base.push(c.as_os_str()),
            Component::CurDir => {}
            Component::ParentDir => {
                if rest.pop().is_none() {
                    base.pop();
                }
            }
            Component::Normal(s) => rest.push(s.to_os_string()),
        }
        // Canonicalise as long as the path exists, so `..` after a link means what the
        // file system means by it.
        if rest.len() == 1 {
            let next = base.join(&rest[0]);
            match next.canonicalize() {
                Ok(real) => {
                    base = real;
                    rest.clear();
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    if std::fs::symlink_metadata(&next).is_ok() {
                        bail!("{}: a symbolic link to nothing", next.display());
                    }
                }
                Err(e) => bail!("{}: cannot be read: {e}", next.display()),
            }
        }
    }
    Ok(rest.iter().fold(base, |p, s| p.join(s)))
}

fn split(target: &Path) -> anyhow::Result<(PathBuf, String)> {
    match (target.parent(), target.file_name()) {
        (Some(parent), Some(name)) => {
            Ok((parent.to_path_buf(), name.to_string_lossy().into_owned()))
        }
        _ => bail!(
            "{}: gallop writes a new folder and renames it into place, so it needs a folder \
             of its own, not a root",
            target.display()
        ),
    }
}

/// `.NAME.gallop-WHAT-PID` beside the target.
fn sibling(parent: &Path, name: &str, what: &str) -> PathBuf {
    parent.join(format!(".{name}.gallop-{what}-{}", std::process::id()))
}

/// Removes the temporary folders of runs that were killed (SIGKILL, a power cut) before
/// they could clean up: `.NAME.gallop-tmp-PID` and `.NAME.gallop-old-PID` whose process is
/// gone and that hold gallop's marker.
fn remove_stale(parent: &Path, name: &str) {
    let Ok(list) = std::fs::read_dir(parent) else {
        return;
    };
    if !Path::new("/proc/self").exists() {
        // Without /proc no PID can be told dead: leave them.
        return;
    }
    for e in list.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let pid = ["tmp", "old"].iter().find_map(|what| {
            file.strip_prefix(&format!(".{name}.gallop-{what}-"))
                .and_then(|p| p.parse::<u32>().ok())
        });
        let Some(pid) = pid else { continue };
        if pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists() {
            continue;
        }
        if read_marker(&e.path()).is_some() {
            cleanup::remove(&e.path());
        }
    }
}

fn read_marker(dir: &Path) -> Option<Marker> {
    let text = std::fs::read_to_string(dir.join(MARKER)).ok()?;
    serde_json::from_str::<Marker>(&text)
        .ok()
        .filter(|m| m.format == MARKER_FORMAT)
}

/// Refuses an output folder that is, lies in or contains `input` (what the command reads).
fn check_clear(
    option: &str,
    shown: &Path,
    target: &Path,
    what: &str,
    input: &Path,
) -> anyhow::Result<()> {
    let input_abs = resolve(input)?;
    let relation = if target == input_abs {
        "is"
    } else if target.starts_with(&input_abs) {
        "lies inside"
    } else if input_abs.starts_with(target) {
        "contains"
    } else {
        return Ok(());
    };
    bail!(
        "{option} {}: {relation} {what} {}; gallop does not write where it reads (it would \
         change or delete what it measures): choose a folder outside it",
        shown.display(),
        input.display()
    )
}

/// May the folder at `target` be replaced? (Absent and empty ones always may.)
fn check_replaceable(
    option: &str,
    shown: &Path,
    target: &Path,
    kind: &str,
    replace: Replace,
) -> anyhow::Result<Existing> {
    let s = shown.display();
    let meta = match std::fs::metadata(target) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Existing::Absent),
        Err(e) => bail!("{option} {s}: cannot read it: {e}"),
    };
    if !meta.is_dir() {
        bail!("{option} {s}: exists and is not a folder; choose a folder name");
    }
    let mut names = Vec::new();
    for e in std::fs::read_dir(target).with_context(|| format!("{option} {s}: cannot list it"))? {
        names.push(e?.file_name().to_string_lossy().into_owned());
    }
    if names.is_empty() {
        return Ok(Existing::Empty);
    }
    // `demo` replaces its own output without being asked, and has no --force to mention.
    let even = if replace == Replace::SameKind {
        ""
    } else {
        ", even with --force"
    };
    let Some(marker) = read_marker(target) else {
        bail!(
            "{option} {s}: is not empty and is not a folder gallop wrote (it has no {MARKER} \
             marker); gallop replaces only its own output folders{even}: choose a new or empty \
             folder, or move its content away yourself"
        );
    };
    let mut foreign: Vec<&String> = names
        .iter()
        .filter(|n| *n != MARKER && !marker.entries.contains(n))
        .collect();
    foreign.sort();
    if !foreign.is_empty() {
        let shown_names: Vec<String> = foreign.iter().take(5).map(|n| format!("`{n}`")).collect();
        let more = if foreign.len() > 5 {
            format!(" and {} more", foreign.len() - 5)
        } else {
            String::new()
        };
        bail!(
            "{option} {s}: holds an earlier output of `gallop {}` but also {}{more}, which \
             gallop did not write; it does not delete them{even}: move them out or choose \
             another folder",
            marker.kind,
            shown_names.join(", ")
        );
    }
    match replace {
        Replace::AnyGallop => Ok(Existing::Gallop),
        Replace::SameKind if marker.kind == kind => Ok(Existing::Gallop),
        Replace::SameKind => bail!(
            "{option} {s}: holds the output of `gallop {}`, not of `gallop {kind}`; choose \
             another folder",
            marker.kind
        ),
        Replace::Nothing => bail!(
            "{option} {s}: holds an earlier output of `gallop {}`; pass --force to replace it, \
             or choose another folder",
            marker.kind
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req<'a>(path: &'a Path, replace: Replace) -> Request<'a> {
        Request {
            option: "--out",
            path,
            kind: "measure",
            replace,
            keep_clear_of: Vec::new(),
        }
    }

    fn write_into(dir: &OutDir, files: &[&str]) {
        for f in files {
            std::fs::write(dir.path().join(f), f).unwrap();
        }
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_new_folder_appears_only_when_committed_and_holds_the_marker() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("a/b/out");
        let dir = OutDir::create(&req(&out, Replace::Nothing)).unwrap();
        assert!(dir.path().starts_with(root.path().join("a/b")));
        assert!(dir.path().join(MARKER).is_file());
        write_into(&dir, &["report.json"]);
        assert!(!out.exists());
        dir.commit().unwrap();
        assert_eq!(entries(&out), [MARKER, "report.json"]);
        let m = read_marker(&out).unwrap();
        assert_eq!(
            (m.kind.as_str(), m.entries.as_slice()),
            ("measure", &["report.json".to_string()][..])
        );
        // Nothing left beside it.
        assert_eq!(entries(&root.path().join("a/b")), ["out"]);
    }

    #[test]
    fn a_failed_run_leaves_the_previous_output_and_no_blocker() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let first = OutDir::create(&req(&out, Replace::Nothing)).unwrap();
        write_into(&first, &["report.json"]);
        first.commit().unwrap();
        let before = std::fs::read(out.join("report.json")).unwrap();
        {
            let failed = OutDir::create(&req(&out, Replace::AnyGallop)).unwrap();
            std::fs::create_dir(failed.path().join("overlay")).unwrap();
            // Dropped without a commit: the run failed.
        }
        assert_eq!(std::fs::read(out.join("report.json")).unwrap(), before);
        assert_eq!(entries(root.path()), ["out"]);
        // And a run into a fresh folder is not blocked by anything.
        let fresh = root.path().join("fresh");
        {
            let failed = OutDir::create(&req(&fresh, Replace::Nothing)).unwrap();
            write_into(&failed, &["overlay"]);
        }
        assert!(!fresh.exists());
        OutDir::create(&req(&fresh, Replace::Nothing))
            .unwrap()
            .commit()
            .unwrap();
    }

    #[test]
    fn force_replaces_a_gallop_folder_whole() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        let first = OutDir::create(&req(&out, Replace::Nothing)).unwrap();
        std::fs::create_dir(first.path().join("overlay")).unwrap();
        std::fs::write(first.path().join("overlay/000100.jpg"), "old").unwrap();
        write_into(&first, &["report.json"]);
        first.commit().unwrap();

        let err = OutDir::create(&req(&out, Replace::Nothing)).unwrap_err();
        assert!(format!("{err:#}").contains("pass --force"), "{err:#}");

        let second = OutDir::create(&req(&out, Replace::AnyGallop)).unwrap();
        write_into(&second, &["report.json"]);
        second.commit().unwrap();
        // No stale overlay of the first run, nothing left beside.
        assert_eq!(entries(&out), [MARKER, "report.json"]);
        assert_eq!(entries(root.path()), ["out"]);
    }

    #[test]
    fn folders_gallop_did_not_write_are_refused_even_with_force() {
        let root = tempfile::tempdir().unwrap();
        let mine = root.path().join("mine");
        std::fs::create_dir(&mine).unwrap();
        std::fs::write(mine.join("notes.txt"), "keep").unwrap();
        let err = OutDir::create(&req(&mine, Replace::AnyGallop)).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("no .gallop-output marker") && msg.contains("even with --force"),
            "{msg}"
        );
        assert_eq!(entries(&mine), ["notes.txt"]);
        // A marker of another program with that name does not count.
        std::fs::write(mine.join(MARKER), "not json").unwrap();
        assert!(OutDir::create(&req(&mine, Replace::AnyGallop)).is_err());

        // A gallop folder the user added a file to.
        let out = root.path().join("out");
        let d = OutDir::create(&req(&out, Replace::Nothing)).unwrap();
        write_into(&d, &["report.json"]);
        d.commit().unwrap();
        std::fs::write(out.join("my-notes.txt"), "keep").unwrap();
        let msg = format!(
            "{:#}",
            OutDir::create(&req(&out, Replace::AnyGallop)).unwrap_err()
        );
        assert!(
            msg.contains("`my-notes.txt`") && msg.contains("did not write"),
            "{msg}"
        );
        // Nothing was made beside either.
        assert_eq!(entries(root.path()), ["mine", "out"]);
    }

    #[test]
    fn a_folder_changed_during_the_run_is_kept_and_so_is_the_new_output() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        OutDir::create(&req(&out, Replace::Nothing))
            .unwrap()
            .commit()
            .unwrap();
        let run = OutDir::create(&req(&out, Replace::AnyGallop)).unwrap();
        write_into(&run, &["report.json"]);
        let tmp = run.path().to_path_buf();
        std::fs::write(out.join("added-meanwhile.txt"), "mine").unwrap();
        let msg = format!("{:#}", run.commit().unwrap_err());
        assert!(msg.contains("`added-meanwhile.txt`"), "{msg}");
        assert!(msg.contains(&format!("kept in {}", tmp.display())), "{msg}");
        assert!(out.join("added-meanwhile.txt").is_file());
        assert!(tmp.join("report.json").is_file());
    }

    #[test]
    fn a_file_in_the_way_is_refused() {
        let root = tempfile::tempdir().unwrap();
        let f = root.path().join("report");
        std::fs::write(&f, "x").unwrap();
        let msg = format!(
            "{:#}",
            OutDir::create(&req(&f, Replace::AnyGallop)).unwrap_err()
        );
        assert!(msg.contains("not a folder"), "{msg}");
    }

    #[test]
    fn an_empty_folder_is_filled_in_place() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("empty");
        std::fs::create_dir(&out).unwrap();
        let d = OutDir::create(&req(&out, Replace::Nothing)).unwrap();
        write_into(&d, &["report.json"]);
        d.commit().unwrap();
        assert_eq!(entries(&out), [MARKER, "report.json"]);
    }

    #[test]
    fn the_capture_is_neither_the_output_nor_inside_or_around_it() {
        let root = tempfile::tempdir().unwrap();
        let cap = root.path().join("cap");
        std::fs::create_dir_all(cap.join("frames")).unwrap();
        for (out, relation) in [
            (cap.clone(), "is the capture"),
            (cap.join("frames"), "lies inside the capture"),
            (cap.join("new/deeper"), "lies inside the capture"),
            (cap.join("frames/../.."), "contains the capture"),
            (root.path().to_path_buf(), "contains the capture"),
        ] {
            let mut r = req(&out, Replace::AnyGallop);
            r.keep_clear_of = vec![("the capture", &cap)];
            let msg = format!("{:#}", OutDir::create(&r).unwrap_err());
            assert!(msg.contains(relation), "{}: {msg}", out.display());
        }
        let beside = root.path().join("out");
        let mut r = req(&beside, Replace::Nothing);
        r.keep_clear_of = vec![("the capture", &cap)];
        OutDir::create(&r).unwrap().commit().unwrap();
    }

    #[test]
    fn same_kind_replaces_only_its_own_command() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("gallop-demo");
        let mut r = req(&out, Replace::SameKind);
        r.kind = "demo";
        OutDir::create(&r).unwrap().commit().unwrap();
        OutDir::create(&r).unwrap().commit().unwrap();
        let mut m = req(&out, Replace::AnyGallop);
        m.kind = "measure";
        OutDir::create(&m).unwrap().commit().unwrap();
        let msg = format!("{:#}", OutDir::create(&r).unwrap_err());
        assert!(
            msg.contains("`gallop measure`, not of `gallop demo`"),
            "{msg}"
        );
    }

    #[test]
    fn paths_resolve_through_dots_and_links() {
        let root = tempfile::tempdir().unwrap();
        let real = root.path().canonicalize().unwrap();
        std::fs::create_dir(real.join("a")).unwrap();
        assert_eq!(resolve(&real.join("a/./b/../c")).unwrap(), real.join("a/c"));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(real.join("a"), real.join("link")).unwrap();
            assert_eq!(resolve(&real.join("link/x")).unwrap(), real.join("a/x"));
            std::os::unix::fs::symlink(real.join("gone"), real.join("dangling")).unwrap();
            assert!(resolve(&real.join("dangling/x")).is_err());
        }
    }

    #[test]
    fn stale_temporary_folders_of_dead_runs_are_removed() {
        let root = tempfile::tempdir().unwrap();
        // PID 0 is never a process of ours: a dead run.
        let stale = root.path().join(".out.gallop-tmp-0");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(
            stale.join(MARKER),
            serde_json::to_string(&Marker {
                format: MARKER_FORMAT.into(),
                kind: "measure".into(),
                version: "0".into(),
                command: vec![],
                entries: vec![],
            })
            .unwrap(),
        )
        .unwrap();
        // Not gallop's: kept.
        let other = root.path().join(".out.gallop-tmp-1");
        std::fs::create_dir(&other).unwrap();
        OutDir::create(&req(&root.path().join("out"), Replace::Nothing))
            .unwrap()
            .commit()
            .unwrap();
        assert_eq!(entries(root.path()), [".out.gallop-tmp-1", "out"]);
    }

    #[test]
    fn files_are_replaced_whole() {
        let root = tempfile::tempdir().unwrap();
        let f = root.path().join("eval.json");
        write_file_atomic("--json", &f, b"one").unwrap();
        write_file_atomic("--json", &f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        assert_eq!(entries(root.path()), ["eval.json"]);
        let msg = format!(
            "{:#}",
            write_file_atomic("--json", root.path(), b"x").unwrap_err()
        );
        assert!(msg.contains("is a folder"), "{msg}");
    }
}
