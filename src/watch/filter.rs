//! Which files the watcher takes: those a reader claims by suffix, or,
//! with `--glob`, those a pattern matches (their path under the watched
//! folder, `/`-separated: `*.jpk-force`, `map*/**/*.csv`). Its own state
//! files never.

use super::WatchError;
use globset::{Glob, GlobSet, GlobSetBuilder};
use std::path::{Path, PathBuf};

/// The test a file's path must pass to be read.
#[derive(Debug, Clone)]
pub struct Filter {
    globs: Option<GlobSet>,
    exclude: Vec<PathBuf>,
}

impl Filter {
    /// Files matching any of `globs` (none: files a reader claims), except
    /// the paths in `exclude`.
    ///
    /// # Errors
    ///
    /// [`WatchError::Glob`] naming a pattern that does not parse.
    pub fn new(globs: &[String], exclude: Vec<PathBuf>) -> Result<Filter, WatchError> {
        let globs = if globs.is_empty() {
            None
        } else {
            let mut b = GlobSetBuilder::new();
            for g in globs {
                b.add(Glob::new(g).map_err(|e| WatchError::Glob {
                    pattern: g.clone(),
                    reason: e.to_string(),
                })?);
            }
            Some(b.build().map_err(|e| WatchError::Glob {
                pattern: globs.join(" "),
                reason: e.to_string(),
            })?)
        };
        Ok(Filter { globs, exclude })
    }

    /// True when the file at `path`, `rel` under its watched folder, is
    /// to be read.
    pub fn takes(&self, path: &Path, rel: &str) -> bool {
        if self.exclude.iter().any(|e| e == path) {
            return false;
        }
        match &self.globs {
            Some(g) => g.is_match(rel),
            None => crate::formats::is_known_suffix(path),
        }
    }
}

/// `path` under `root`, `/`-separated on every platform (what curve ids
/// and globs use); `None` when it is not under `root`.
pub fn relative(root: &Path, path: &Path) -> Option<String> {
    let rel = path.strip_prefix(root).ok()?;
    let parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    (!parts.is_empty()).then(|| parts.join("/"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suffixes_by_default_globs_when_given_state_files_never() {
        let root = Path::new("data");
        let state = root.join("state.json");
        let f = Filter::new(&[], vec![state.clone()]).unwrap();
        assert!(f.takes(&root.join("a b/c é.jpk-force"), "a b/c é.jpk-force"));
        assert!(!f.takes(&root.join("x.jpk-force.tmp"), "x.jpk-force.tmp"));
        let g = Filter::new(&["*.json".into()], vec![state.clone()]).unwrap();
        assert!(g.takes(&root.join("sub/x.json"), "sub/x.json"));
        assert!(!g.takes(&state, "state.json"));
        assert!(!g.takes(&root.join("x.csv"), "x.csv"));
        let e = Filter::new(&["a[".into()], vec![]).unwrap_err().to_string();
        assert!(e.contains("a["), "{e}");
    }

    #[test]
    fn relative_paths_use_slashes() {
        let root = Path::new("data");
        assert_eq!(
            relative(root, &root.join("map 1").join("ü.csv")).as_deref(),
            Some("map 1/ü.csv")
        );
        assert_eq!(relative(root, Path::new("other/x.csv")), None);
    }
}
