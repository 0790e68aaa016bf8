//! A clip library: a folder of BVH files sorted into categories by subfolder.
//!
//! `root/walk/a.bvh` is clip `a` in category `walk`; files directly under `root` go to the
//! category `uncategorized`. Deeper folders count as their top-level subfolder's category.
//! A file that fails to import is reported in [`Library::failures`] and does not stop the
//! rest from loading.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::clip::Motion;
use super::retarget::{Family, ImportOptions, ImportReport, import_bvh_file};

/// Category of clips lying directly in the library folder.
pub const UNCATEGORIZED: &str = "uncategorized";

/// Options of [`Library::load`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LibraryOptions {
    /// Import options for every clip.
    pub import: ImportOptions,
    /// Source frame rates to use instead of a file's header, by file name (e.g.
    /// `"cmu_salsa_aclstm10_daz.bvh" => 60.0`).
    pub source_fps: BTreeMap<String, f64>,
}

/// One clip of the library.
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    /// File stem, e.g. `cmu_02_01_walk_mb`.
    pub name: String,
    /// Category (subfolder name).
    pub category: String,
    /// The file it came from.
    pub path: PathBuf,
    /// Path relative to the library folder, with `/` separators: the clip's source.
    pub source: String,
    /// The imported motion.
    pub motion: Motion,
    /// What the import did (family, mapping, source fps...).
    pub report: ImportReport,
}

impl Clip {
    /// Duration of the imported motion, seconds.
    pub fn duration(&self) -> f64 {
        self.motion.duration()
    }

    /// Frame rate of the imported motion.
    pub fn fps(&self) -> f64 {
        self.motion.fps()
    }

    /// Frame rate of the source file (after any override).
    pub fn source_fps(&self) -> f64 {
        self.report.source_fps
    }

    /// Skeleton family of the source file.
    pub fn family(&self) -> Family {
        self.report.family
    }
}

/// A file that could not be imported.
#[derive(Debug, Clone, PartialEq)]
pub struct LibraryFailure {
    /// The file.
    pub path: PathBuf,
    /// Why, as text.
    pub error: String,
}

/// Why a library could not be loaded at all.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// The folder could not be listed.
    #[error("cannot read clip folder {path}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Clips sorted by category.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Library {
    /// All clips, sorted by category then name.
    pub clips: Vec<Clip>,
    /// Files that failed to import.
    pub failures: Vec<LibraryFailure>,
}

impl Library {
    /// Loads every `.bvh` file under `root` (case-insensitive extension, symlinks followed,
    /// at most 8 folders deep).
    pub fn load(root: impl AsRef<Path>, options: &LibraryOptions) -> Result<Library, LibraryError> {
        let root = root.as_ref();
        let mut files = Vec::new();
        collect(root, 0, &mut files)?;
        files.sort();
        let mut lib = Library::default();
        for path in files {
            let rel = path.strip_prefix(root).unwrap_or(&path);
            let parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            let category = if parts.len() > 1 {
                parts[0].clone()
            } else {
                UNCATEGORIZED.to_string()
            };
            let file_name = parts.last().cloned().unwrap_or_default();
            let mut import = options.import.clone();
            if let Some(&fps) = options.source_fps.get(&file_name) {
                import.source_fps = Some(fps);
            }
            match import_bvh_file(&path, &import) {
                Ok(imported) => lib.clips.push(Clip {
                    name: path
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    category,
                    source: parts.join("/"),
                    path: path.clone(),
                    motion: imported.motion,
                    report: imported.report,
                }),
                Err(e) => lib.failures.push(LibraryFailure {
                    path: path.clone(),
                    error: error_chain(&e),
                }),
            }
        }
        lib.clips
            .sort_by(|a, b| (&a.category, &a.name).cmp(&(&b.category, &b.name)));
        Ok(lib)
    }

    /// Category names, sorted, each once.
    pub fn categories(&self) -> Vec<&str> {
        let mut c: Vec<&str> = self.clips.iter().map(|c| c.category.as_str()).collect();
        c.dedup();
        c
    }

    /// Clips of one category.
    pub fn in_category<'a>(&'a self, category: &'a str) -> impl Iterator<Item = &'a Clip> + 'a {
        self.clips.iter().filter(move |c| c.category == category)
    }

    /// The clip called `name` (file stem), if any.
    pub fn get(&self, name: &str) -> Option<&Clip> {
        self.clips.iter().find(|c| c.name == name)
    }
}

fn collect(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), LibraryError> {
    let io = |source| LibraryError::Io {
        path: dir.to_path_buf(),
        source,
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_dir() {
            if depth < 8 {
                collect(&path, depth + 1, out)?;
            }
        } else if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("bvh"))
        {
            out.push(path);
        }
    }
    Ok(())
}

/// An error and its sources as one line.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}
