//! The cache folder: the model base and the grasp controllers learned from the
//! simulator once and reused, each with a small key file; a key or format
//! mismatch, or an unreadable file, means "learn again". All writes are atomic.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use fuzzyvision::positioning::PositioningModel;
use fuzzyvision::recognition::{ModelBase, MODEL_BASE_VERSION};
use fuzzyvision::robot::HandEye;
use serde::{Deserialize, Serialize};

/// Version of the demo's cache layout and keys; bump when what is learned changes.
/// (3: session 6 — two-line fallback configurations and hole refinement change
/// what `learn-catalogue` learns; 4: session 8 — line end trimming changes
/// the features learned from.)
pub const CACHE_VERSION: u32 = 4;

/// Describes what a cached file was learned from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheKey {
    /// Always "fuzzyvision-demo-cache".
    pub format: String,
    /// [`CACHE_VERSION`] when written.
    pub version: u32,
    /// What was learned, how (parameters as text).
    pub learned_from: String,
}

impl CacheKey {
    /// The key for the given description.
    pub fn new(learned_from: String) -> CacheKey {
        CacheKey {
            format: "fuzzyvision-demo-cache".into(),
            version: CACHE_VERSION,
            learned_from,
        }
    }
}

/// The cache folder.
pub struct Cache {
    dir: PathBuf,
}

/// Writes `bytes` to `path` atomically (a temporary file in the same folder, then rename).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot create a file in {}", dir.display()))?;
    tmp.write_all(bytes)?;
    tmp.flush()?;
    tmp.persist(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Why a cached entry was not used.
pub enum Miss {
    /// Nothing cached yet.
    Absent,
    /// Cached from other settings or another version.
    Stale,
    /// The file could not be read.
    Unreadable(String),
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Miss::Absent => write!(f, "not cached yet"),
            Miss::Stale => write!(f, "cached from other settings or another version"),
            Miss::Unreadable(e) => write!(f, "cached file unusable ({e})"),
        }
    }
}

impl Cache {
    /// The cache at `dir` (created on first write).
    pub fn new(dir: &Path) -> Cache {
        Cache {
            dir: dir.to_path_buf(),
        }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn key_ok(&self, name: &str, key: &CacheKey) -> Result<(), Miss> {
        let path = self.dir.join(format!("{name}.key.json"));
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(_) => return Err(Miss::Absent),
        };
        match serde_json::from_str::<CacheKey>(&text) {
            Ok(k) if &k == key => Ok(()),
            Ok(_) => Err(Miss::Stale),
            Err(_) => Err(Miss::Stale),
        }
    }

    fn store(&self, name: &str, file: &str, text: &str, key: &CacheKey) -> anyhow::Result<()> {
        // data first, key last: a key only ever describes a complete data file
        write_atomically(&self.dir.join(file), text.as_bytes())?;
        write_atomically(
            &self.dir.join(format!("{name}.key.json")),
            serde_json::to_string_pretty(key)?.as_bytes(),
        )
    }

    /// The cached model base, if it was learned with `key`.
    pub fn model_base(&self, key: &CacheKey) -> Result<ModelBase, Miss> {
        self.key_ok("models", key)?;
        ModelBase::load(&self.dir.join("models.json")).map_err(|e| Miss::Unreadable(e.to_string()))
    }

    /// Stores the model base.
    pub fn store_model_base(&self, mb: &ModelBase, key: &CacheKey) -> anyhow::Result<()> {
        self.store("models", "models.json", &mb.to_json_string(), key)
    }

    /// The key of the model base learned with these settings.
    pub fn model_base_key(parts: &[&str], views: usize, seed: u64) -> CacheKey {
        CacheKey::new(format!(
            "model base v{MODEL_BASE_VERSION}: parts {}; {views} simulated views each; seed {seed}",
            parts.join(",")
        ))
    }

    /// The cached controller of `part` and its hand-eye map, if trained with `key`.
    pub fn controller(
        &self,
        part: &str,
        key: &CacheKey,
    ) -> Result<(PositioningModel, HandEye), Miss> {
        let name = format!("grasp-{part}");
        self.key_ok(&name, key)?;
        let read = |file: String| {
            std::fs::read_to_string(self.dir.join(file))
                .map_err(|e| Miss::Unreadable(e.to_string()))
        };
        let model = PositioningModel::from_json(&read(format!("{name}.json"))?)
            .map_err(|e| Miss::Unreadable(e.to_string()))?;
        let hand_eye: HandEye = serde_json::from_str(&read(format!("{name}.handeye.json"))?)
            .map_err(|e| Miss::Unreadable(e.to_string()))?;
        Ok((model, hand_eye))
    }

    /// Stores the controller of `part` and its hand-eye map.
    pub fn store_controller(
        &self,
        part: &str,
        model: &PositioningModel,
        hand_eye: &HandEye,
        key: &CacheKey,
    ) -> anyhow::Result<()> {
        let name = format!("grasp-{part}");
        write_atomically(
            &self.dir.join(format!("{name}.handeye.json")),
            serde_json::to_string_pretty(hand_eye)?.as_bytes(),
        )?;
        self.store(&name, &format!("{name}.json"), &model.to_json(), key)
    }

    /// The path of a controller file (for the report).
    pub fn controller_path(&self, part: &str) -> PathBuf {
        self.dir.join(format!("grasp-{part}.json"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_mismatch_or_a_corrupt_file_is_a_miss() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache::new(dir.path());
        let key = Cache::model_base_key(&["slat3"], 10, 1);
        assert!(matches!(cache.model_base(&key), Err(Miss::Absent)));
        cache.store_model_base(&ModelBase::new(), &key).unwrap();
        assert!(cache.model_base(&key).is_ok());
        let other = Cache::model_base_key(&["slat3"], 11, 1);
        assert!(matches!(cache.model_base(&other), Err(Miss::Stale)));
        std::fs::write(dir.path().join("models.json"), "{ not json").unwrap();
        assert!(matches!(cache.model_base(&key), Err(Miss::Unreadable(_))));
        std::fs::write(dir.path().join("models.key.json"), "garbage").unwrap();
        assert!(matches!(cache.model_base(&key), Err(Miss::Stale)));
    }
}
