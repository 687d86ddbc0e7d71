//! The PCD archive: one file per segmented window (ascii as in the paper, or binary), kept
//! under a size, count and age limit by deleting the oldest files first.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use layerguard_cloud::PointCloud;
use layerguard_cloud::pcd::{self, Encoding};
use serde::Deserialize;

/// PCD data encoding of archived windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArchiveEncoding {
    /// `DATA ascii`, as the paper's Subprocess 1 writes.
    Ascii,
    /// `DATA binary`: about 3x smaller and faster.
    Binary,
}

/// Archive settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArchiveConfig {
    /// Directory; `None` (the default) archives nothing.
    pub dir: Option<PathBuf>,
    /// Encoding; default ascii.
    pub encoding: ArchiveEncoding,
    /// Most files kept; default 2000.
    pub max_files: usize,
    /// Most bytes kept; default 2 GB.
    pub max_bytes: u64,
    /// Files older than this are deleted, s; default one week.
    pub max_age_s: u64,
}

impl Default for ArchiveConfig {
    fn default() -> Self {
        Self {
            dir: None,
            encoding: ArchiveEncoding::Ascii,
            max_files: 2000,
            max_bytes: 2_000_000_000,
            max_age_s: 7 * 24 * 3600,
        }
    }
}

/// Writes windows and enforces the limits.
pub struct Archive {
    cfg: ArchiveConfig,
    dir: PathBuf,
}

impl Archive {
    /// Opens (creates) the archive directory; `None` when archiving is off.
    pub fn open(cfg: &ArchiveConfig) -> std::io::Result<Option<Self>> {
        let Some(dir) = &cfg.dir else { return Ok(None) };
        std::fs::create_dir_all(dir)?;
        Ok(Some(Self {
            cfg: cfg.clone(),
            dir: dir.clone(),
        }))
    }

    /// Writes one window as `<cell>-w<id>-<stamp>.pcd` and prunes; returns the file written.
    /// The file is written as `….pcd.part` and renamed when whole: a failed write (a full
    /// disk) leaves no partial file, and a reader never sees one being written.
    pub fn write(
        &self,
        cell: &str,
        window: u64,
        stamp_ns: u64,
        cloud: &PointCloud,
    ) -> Result<PathBuf, pcd::PcdError> {
        let path = self.dir.join(format!("{cell}-w{window:06}-{stamp_ns}.pcd"));
        let enc = match self.cfg.encoding {
            ArchiveEncoding::Ascii => Encoding::Ascii,
            ArchiveEncoding::Binary => Encoding::Binary,
        };
        let part = path.with_extension("pcd.part");
        if let Err(e) =
            pcd::write(&part, cloud, enc).and_then(|()| Ok(std::fs::rename(&part, &path)?))
        {
            let _ = std::fs::remove_file(&part);
            return Err(e);
        }
        if let Err(e) = self.prune() {
            tracing::warn!("Could not prune the archive {}: {e}.", self.dir.display());
        }
        Ok(path)
    }

    /// Deletes the oldest files until every limit holds.
    pub fn prune(&self) -> std::io::Result<()> {
        prune(
            &self.dir,
            self.cfg.max_files,
            self.cfg.max_bytes,
            Duration::from_secs(self.cfg.max_age_s),
        )
    }
}

fn prune(dir: &Path, max_files: usize, max_bytes: u64, max_age: Duration) -> std::io::Result<()> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "pcd") {
            let meta = entry.metadata()?;
            files.push((
                meta.modified().unwrap_or(SystemTime::UNIX_EPOCH),
                path,
                meta.len(),
            ));
        }
    }
    // Oldest first; the window id in the name breaks ties between files of one second.
    files.sort();
    let now = SystemTime::now();
    let mut total: u64 = files.iter().map(|f| f.2).sum();
    let mut count = files.len();
    for (modified, path, len) in files {
        let too_old = now.duration_since(modified).is_ok_and(|age| age > max_age);
        if count <= max_files && total <= max_bytes && !too_old {
            continue;
        }
        std::fs::remove_file(&path)?;
        count -= 1;
        total -= len;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn keeps_the_newest_files_within_the_count_limit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let cfg = ArchiveConfig {
            dir: Some(dir.path().to_owned()),
            max_files: 3,
            ..ArchiveConfig::default()
        };
        let a = Archive::open(&cfg).expect("open").expect("on");
        let cloud = PointCloud::new(vec![Point3::new(1.0, 2.0, 3.0)]);
        for w in 0..5 {
            a.write("c1", w, 100 + w, &cloud).expect("write");
        }
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .expect("list")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            vec![
                "c1-w000002-102.pcd",
                "c1-w000003-103.pcd",
                "c1-w000004-104.pcd"
            ]
        );
        let text = std::fs::read_to_string(dir.path().join("c1-w000004-104.pcd")).expect("read");
        assert!(text.contains("DATA ascii") && text.trim_end().ends_with("1 2 3"));
    }

    #[test]
    fn byte_limit_removes_oldest() {
        let dir = tempfile::tempdir().expect("tempdir");
        let cfg = ArchiveConfig {
            dir: Some(dir.path().to_owned()),
            max_bytes: 1,
            ..ArchiveConfig::default()
        };
        let a = Archive::open(&cfg).expect("open").expect("on");
        a.write("c1", 0, 1, &PointCloud::new(vec![Point3::origin()]))
            .expect("write");
        assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 0);
    }
}
