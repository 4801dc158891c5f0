//! The model base: learned part models with their fuzzy rules, in a versioned, human-readable JSON file written atomically.
//!
//! File layout (format version [`MODEL_BASE_VERSION`]):
//!
//! ```json
//! { "format": "fuzzyvision-model-base", "version": 1,
//!   "parts": [ { "name": "nut", "views": 30, "reference_view": 4,
//!                "lines": [{"p0": [x, y], "p1": [x, y]}, …],
//!                "ellipses": [{"center": [x, y], "semi_axes": [a, b], "angle_rad": t}, …],
//!                "outline": [[x, y], …], "center": [x, y], "axis_deg": 12.5,
//!                "configurations": [ { "kind": "conic_three_lines", "conic": 0, "lines": [2, 0, 1],
//!                                      "views_seen": 27, "rule": { "antecedents": […], "consequent": "nut" } }, … ] } ] }
//! ```
//!
//! Geometry is in the part's reference view's image frame (pixels). Every
//! rule's antecedents are the configuration's invariants in order, then
//! optionally one colour antecedent (`hue`, circular degrees, or
//! `intensity`, 0–255).

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::configurations::{Configuration, Conic, Primitives, Segment};
use super::{RecognitionError, Result};
use crate::fuzzy::{Domain, Rule};
use crate::geometry::Ellipse;

/// The `format` field of every model base file.
pub const MODEL_BASE_FORMAT: &str = "fuzzyvision-model-base";
/// The format version this build reads and writes.
pub const MODEL_BASE_VERSION: u64 = 1;

/// A straight segment of a part model, reference-frame pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModelLine {
    /// First endpoint.
    pub p0: [f64; 2],
    /// Second endpoint.
    pub p1: [f64; 2],
}

/// One learned configuration of a part and its subrule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfiguration {
    /// Which features (indices into the part's lines and ellipses).
    #[serde(flatten)]
    pub configuration: Configuration,
    /// In how many learning views it was found.
    pub views_seen: usize,
    /// The subrule: invariant antecedents, then optionally a colour antecedent.
    pub rule: Rule,
}

impl ModelConfiguration {
    /// Whether the rule carries a colour antecedent.
    pub fn has_colour(&self) -> bool {
        self.rule.antecedents.len() > self.configuration.kind().invariant_count()
    }
}

/// A learned part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartModel {
    /// The part's name (the rules' consequent).
    pub name: String,
    /// Number of views it was learned from.
    pub views: usize,
    /// Index of the view whose image frame is the model frame.
    pub reference_view: usize,
    /// Stable straight segments, reference-frame pixels.
    pub lines: Vec<ModelLine>,
    /// Stable ellipses, reference-frame pixels.
    pub ellipses: Vec<Ellipse>,
    /// Outline polygon (convex hull of the features), reference-frame pixels.
    pub outline: Vec<[f64; 2]>,
    /// Centre (centroid of the outline), reference-frame pixels.
    pub center: [f64; 2],
    /// Direction of the principal axis in the reference frame, degrees.
    pub axis_deg: f64,
    /// The configurations and their subrules.
    pub configurations: Vec<ModelConfiguration>,
}

impl PartModel {
    /// The model's features as grouping primitives (same indices).
    pub fn primitives(&self) -> Primitives {
        Primitives {
            lines: self
                .lines
                .iter()
                .map(|l| {
                    Segment::new(l.p0, l.p1).unwrap_or(Segment {
                        p0: l.p0,
                        p1: l.p1,
                        line: nalgebra::Vector3::new(1.0, 0.0, -l.p0[0]),
                        length: 0.0,
                    })
                })
                .collect(),
            conics: self.ellipses.iter().map(|e| Conic::new(*e)).collect(),
        }
    }

    /// Checks internal consistency; the reason when it is not.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !valid_name(&self.name) {
            return Err(format!("invalid part name `{}`", self.name));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for l in &self.lines {
            if !finite(&[l.p0[0], l.p0[1], l.p1[0], l.p1[1]]) || Segment::new(l.p0, l.p1).is_none()
            {
                return Err(format!("part `{}`: degenerate line", self.name));
            }
        }
        for e in &self.ellipses {
            if Ellipse::new(e.center, e.semi_axes[0], e.semi_axes[1], e.angle_rad).is_err() {
                return Err(format!("part `{}`: degenerate ellipse", self.name));
            }
        }
        if !finite(&self.center) || !self.axis_deg.is_finite() {
            return Err(format!("part `{}`: non-finite centre or axis", self.name));
        }
        if self.outline.len() < 3 || !self.outline.iter().all(|p| finite(p)) {
            return Err(format!(
                "part `{}`: outline needs at least 3 finite points",
                self.name
            ));
        }
        if self.configurations.is_empty() {
            return Err(format!("part `{}` has no configurations", self.name));
        }
        for (i, c) in self.configurations.iter().enumerate() {
            let ok_idx = match c.configuration {
                Configuration::ConicThreeLines { conic, lines } => {
                    conic < self.ellipses.len() && lines.iter().all(|&l| l < self.lines.len())
                }
                Configuration::ConicPair { conics } => {
                    conics.iter().all(|&k| k < self.ellipses.len()) && conics[0] != conics[1]
                }
                Configuration::ConicTwoLines { conic, lines } => {
                    conic < self.ellipses.len()
                        && lines.iter().all(|&l| l < self.lines.len())
                        && lines[0] != lines[1]
                }
            };
            if !ok_idx {
                return Err(format!(
                    "part `{}`, configuration {i}: feature index out of range",
                    self.name
                ));
            }
            let n = c.configuration.kind().invariant_count();
            let m = c.rule.antecedents.len();
            if m != n && m != n + 1 {
                return Err(format!(
                    "part `{}`, configuration {i}: {m} antecedents for {n} invariants",
                    self.name
                ));
            }
            for (k, a) in c.rule.antecedents.iter().enumerate() {
                if !(a.set.alpha.is_finite() && a.set.beta.is_finite() && a.set.beta > 0.0) {
                    return Err(format!(
                        "part `{}`, configuration {i}: antecedent {k} needs finite alpha and beta > 0",
                        self.name
                    ));
                }
                let colour = k >= n;
                let domain_ok = if colour {
                    (a.variable == "hue" && a.domain == Domain::CircularDeg)
                        || (a.variable == "intensity" && a.domain == Domain::Linear)
                } else {
                    a.domain == Domain::Linear
                };
                if !domain_ok {
                    return Err(format!(
                        "part `{}`, configuration {i}: unexpected antecedent `{}`",
                        self.name, a.variable
                    ));
                }
            }
            if c.rule.consequent != self.name {
                return Err(format!(
                    "part `{}`, configuration {i}: rule concludes `{}`",
                    self.name, c.rule.consequent
                ));
            }
        }
        Ok(())
    }
}

/// Whether a part name can be stored: 1–64 ASCII letters, digits, `_`, `-`.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Many part models.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelBase {
    /// The parts, in the order they were first learned.
    pub parts: Vec<PartModel>,
}

#[derive(Serialize)]
struct FileOut<'a> {
    format: &'a str,
    version: u64,
    parts: &'a [PartModel],
}

impl ModelBase {
    /// An empty model base.
    pub fn new() -> ModelBase {
        ModelBase::default()
    }

    /// The part named `name`.
    pub fn part(&self, name: &str) -> Option<&PartModel> {
        self.parts.iter().find(|p| p.name == name)
    }

    /// Adds a part, or replaces the part of the same name (keeping its place).
    pub fn upsert(&mut self, part: PartModel) {
        match self.parts.iter_mut().find(|p| p.name == part.name) {
            Some(p) => *p = part,
            None => self.parts.push(part),
        }
    }

    /// Total number of subrules.
    pub fn rule_count(&self) -> usize {
        self.parts.iter().map(|p| p.configurations.len()).sum()
    }

    /// Every subrule in the paper's form, one per line, grouped by part.
    pub fn rules_text(&self) -> String {
        let mut s = String::new();
        for p in &self.parts {
            for c in &p.configurations {
                s.push_str(&c.rule.to_string());
                s.push('\n');
            }
        }
        s
    }

    /// Serialises to pretty JSON with the format header.
    pub fn to_json_string(&self) -> String {
        let out = FileOut {
            format: MODEL_BASE_FORMAT,
            version: MODEL_BASE_VERSION,
            parts: &self.parts,
        };
        // Serialising plain data with finite numbers cannot fail.
        serde_json::to_string_pretty(&out).unwrap_or_default() + "\n"
    }

    /// Parses and validates a model base; `origin` names it in errors.
    pub fn from_json_str(text: &str, origin: &str) -> Result<ModelBase> {
        let corrupt = |reason: String| RecognitionError::CorruptModelBase {
            path: origin.to_string(),
            reason,
        };
        if text.trim().is_empty() {
            return Err(corrupt("the file is empty".into()));
        }
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| corrupt(format!("not JSON ({e})")))?;
        let obj = v
            .as_object()
            .ok_or_else(|| corrupt("top level is not a JSON object".into()))?;
        if obj.get("format").and_then(|f| f.as_str()) != Some(MODEL_BASE_FORMAT) {
            return Err(corrupt(format!(
                "missing \"format\": \"{MODEL_BASE_FORMAT}\""
            )));
        }
        let version = obj
            .get("version")
            .and_then(|f| f.as_u64())
            .ok_or_else(|| corrupt("missing or non-integer \"version\"".into()))?;
        if version != MODEL_BASE_VERSION {
            return Err(RecognitionError::WrongVersion {
                path: origin.to_string(),
                found: version,
                expected: MODEL_BASE_VERSION,
            });
        }
        let parts_v = obj
            .get("parts")
            .cloned()
            .ok_or_else(|| corrupt("missing \"parts\"".into()))?;
        let parts: Vec<PartModel> =
            serde_json::from_value(parts_v).map_err(|e| corrupt(format!("bad part: {e}")))?;
        let mut names = std::collections::HashSet::new();
        for p in &parts {
            p.validate().map_err(corrupt)?;
            if !names.insert(p.name.clone()) {
                return Err(corrupt(format!("part `{}` appears twice", p.name)));
            }
        }
        Ok(ModelBase { parts })
    }

    /// Reads a model base file. A missing, empty, corrupt or other-version
    /// file is an error naming the file.
    pub fn load(path: &Path) -> Result<ModelBase> {
        let text = std::fs::read_to_string(path).map_err(|source| RecognitionError::Io {
            path: path.display().to_string(),
            source,
        })?;
        ModelBase::from_json_str(&text, &path.display().to_string())
    }

    /// Reads a model base file, or an empty model base when the file does not
    /// exist. Any other problem is an error.
    pub fn load_or_new(path: &Path) -> Result<ModelBase> {
        if !path.exists() {
            return Ok(ModelBase::new());
        }
        ModelBase::load(path)
    }

    /// Writes atomically: to a temporary file in the same directory, flushed
    /// to disk, then renamed over `path`. A failure leaves any existing file
    /// untouched.
    pub fn save(&self, path: &Path) -> Result<()> {
        let io = |source| RecognitionError::Io {
            path: path.display().to_string(),
            source,
        };
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        let mut tmp = tempfile::NamedTempFile::new_in(&dir).map_err(io)?;
        tmp.write_all(self.to_json_string().as_bytes())
            .map_err(io)?;
        tmp.as_file().sync_all().map_err(io)?;
        tmp.persist(path).map_err(|e| io(e.error))?;
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fuzzy::{Antecedent, FuzzySet};

    pub(crate) fn toy_part(name: &str) -> PartModel {
        PartModel {
            name: name.into(),
            views: 3,
            reference_view: 0,
            lines: vec![
                ModelLine {
                    p0: [0.0, 0.0],
                    p1: [10.0, 0.0],
                },
                ModelLine {
                    p0: [10.0, 0.0],
                    p1: [10.0, 10.0],
                },
                ModelLine {
                    p0: [10.0, 10.0],
                    p1: [0.0, 10.0],
                },
            ],
            ellipses: vec![Ellipse::new([5.0, 5.0], 2.0, 1.5, 0.3).unwrap()],
            outline: vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]],
            center: [5.0, 5.0],
            axis_deg: 0.0,
            configurations: vec![ModelConfiguration {
                configuration: Configuration::ConicThreeLines {
                    conic: 0,
                    lines: [0, 1, 2],
                },
                views_seen: 3,
                rule: Rule::new(
                    vec![
                        Antecedent::linear("inv1", FuzzySet::bell(1.4, 0.086).unwrap()),
                        Antecedent::linear("inv2", FuzzySet::bell(3.2, 0.145).unwrap()),
                        Antecedent::linear("inv3", FuzzySet::bell(2.5, 0.14).unwrap()),
                        Antecedent::circular_deg("hue", FuzzySet::bell(283.0, 7.0).unwrap()),
                    ],
                    name,
                ),
            }],
        }
    }

    #[test]
    fn round_trip_through_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        let mut mb = ModelBase::new();
        mb.upsert(toy_part("nut"));
        mb.upsert(toy_part("cube"));
        mb.save(&path).unwrap();
        let back = ModelBase::load(&path).unwrap();
        assert_eq!(back, mb);
        // replacing keeps the order
        let mut p = toy_part("nut");
        p.views = 9;
        mb.upsert(p);
        assert_eq!(mb.parts[0].views, 9);
        assert_eq!(mb.parts.len(), 2);
        assert!(mb.rules_text().starts_with(
            "IF (inv1 ≈ 1.40±0.09) AND (inv2 ≈ 3.20±0.14) AND (inv3 ≈ 2.50±0.14) AND (hue ≈ 283±7) THEN (part is nut)\n"
        ));
    }

    #[test]
    fn refuses_bad_files_with_clear_reasons() {
        let good = {
            let mut mb = ModelBase::new();
            mb.upsert(toy_part("nut"));
            mb.to_json_string()
        };
        let e = ModelBase::from_json_str("", "m").unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        let e = ModelBase::from_json_str("{not json", "m")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not JSON"), "{e}");
        let other = good.replace("\"version\": 1", "\"version\": 2");
        let e = ModelBase::from_json_str(&other, "m").unwrap_err();
        assert!(
            matches!(e, RecognitionError::WrongVersion { found: 2, .. }),
            "{e}"
        );
        let bad_idx = good.replace("\"conic\": 0", "\"conic\": 7");
        let e = ModelBase::from_json_str(&bad_idx, "m")
            .unwrap_err()
            .to_string();
        assert!(e.contains("out of range"), "{e}");
        let bad_beta = good.replacen("\"beta\": 0.086", "\"beta\": -1.0", 1);
        assert!(ModelBase::from_json_str(&bad_beta, "m").is_err());
        let no_fmt = good.replace(MODEL_BASE_FORMAT, "something-else");
        assert!(ModelBase::from_json_str(&no_fmt, "m").is_err());
        let missing = ModelBase::load(Path::new("/nonexistent/dir/m.json"))
            .unwrap_err()
            .to_string();
        assert!(missing.contains("/nonexistent/dir/m.json"), "{missing}");
    }

    #[test]
    fn failed_save_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        std::fs::write(&path, b"old bytes").unwrap();
        // a directory of that name cannot be replaced by a file
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("keep"), b"x").unwrap();
        let mut mb = ModelBase::new();
        mb.upsert(toy_part("nut"));
        assert!(mb.save(&sub).is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old bytes");
        assert!(sub.join("keep").exists());
    }
}
