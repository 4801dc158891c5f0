//! Fuzzy Invariant Indexing: configurations, acquisition from views, model base, indexing, verification.
//!
//! The two phases of the paper's Table 1:
//!
//! * **Acquisition** ([`learn_part`]): from views of one part alone (no pose
//!   labels) the features of every view are grouped into configurations
//!   ([`configurations`]), the views are registered to a reference view by
//!   the same indexing-and-verification machinery the recogniser uses, the
//!   configurations are put into correspondence through that registration,
//!   and one fuzzy subrule per stable configuration is learned (α = mean,
//!   β = standard deviation of each invariant, with a floor). The part model
//!   keeps the reference view's stable features in the reference view's
//!   image frame, so verification can project them.
//! * **Recognition** ([`Recognizer`]): edges → features → configurations →
//!   invariants → rule evaluation through an index over invariant space
//!   ([`index`]) → hypotheses → verification ([`verification`]): a homography
//!   `image_from_model` from the configuration correspondence, refined on
//!   matched features, the whole model projected and scored against the edge
//!   evidence, conflicts over shared evidence resolved greedily.
//!
//! The model base ([`model_base`]) is a versioned JSON file written atomically.

pub mod acquisition;
pub mod colour;
mod concentric;
pub mod configurations;
mod holes;
pub mod index;
pub mod model_base;
pub mod verification;

use std::time::Instant;

use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::edges::Edges;
use crate::features::{FeatureParams, Features};
use crate::fuzzy::Inference;

pub use acquisition::{
    extract_view, learn_part, learn_part_from_features, LearnParams, ViewFeatures,
};
pub use configurations::{Configuration, GroupingParams, Primitives};
pub use model_base::{ModelBase, PartModel, MODEL_BASE_FORMAT, MODEL_BASE_VERSION};
pub use verification::Recognizer;

/// Errors of recognition and learning.
#[derive(Debug, thiserror::Error)]
pub enum RecognitionError {
    /// `learn` was given no views.
    #[error("no views given to learn part `{0}` from")]
    NoViews(String),
    /// No configuration (conic with three lines, or conic pair) was found in the views.
    #[error("no configuration (a conic with three lines, or a pair of conics) was found in the views of part `{0}`")]
    NoConfigurations(String),
    /// A part name that cannot be stored.
    #[error("invalid part name `{0}`: use 1–64 letters, digits, `_` or `-`")]
    InvalidName(String),
    /// Reading or writing a model base failed.
    #[error("model base {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A model base file is not valid.
    #[error("model base {path} is not a valid fuzzyvision model base: {reason}")]
    CorruptModelBase {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A model base of another format version.
    #[error(
        "model base {path} has format version {found}, this build reads version {expected} only"
    )]
    WrongVersion {
        /// The file.
        path: String,
        /// Version found.
        found: u64,
        /// Version supported.
        expected: u64,
    },
    /// An image with zero width or height.
    #[error("image is empty ({0}×{1} pixels)")]
    EmptyImage(u32, u32),
    /// A lower stage failed.
    #[error("{0}")]
    Stage(String),
}

/// Result type of recognition and learning.
pub type Result<T> = std::result::Result<T, RecognitionError>;

/// One recognised part instance.
///
/// Pixel coordinates: x right, y down, origin at the top-left pixel's centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Name of the part.
    pub part: String,
    /// Credibility of the best hypothesis of this instance (Eq. 9), in (0, 1].
    pub credibility: f64,
    /// Verification score: supported fraction of the projected model
    /// contours minus the contradiction penalty, after conflict resolution.
    pub score: f64,
    /// Centre of the part (its reference outline's centroid, projected), pixels.
    pub center: [f64; 2],
    /// In-plane angle of the part's principal axis in the image, degrees,
    /// from the x axis towards y (clockwise on screen), in (−90, 90]: the
    /// axis (the direction of the part's longest straight edge) is a line,
    /// not a direction; `homography` holds the full orientation.
    pub angle_deg: f64,
    /// `image_from_model`, row-major, scaled so that the last entry is 1
    /// (when it is not 0); the model frame is the part's reference view.
    pub homography: [f64; 9],
    /// The part's outline polygon projected into the image, pixels.
    pub outline: Vec<[f64; 2]>,
}

/// A detection declined as ambiguous: the image supports another
/// interpretation of the same evidence about as well (see
/// [`RecognitionParams::ambiguity_margin`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ambiguity {
    /// The interpretation conflict resolution preferred.
    pub detection: Detection,
    /// The one it preferred it to, with its score before conflict resolution.
    pub rival: Detection,
}

/// Time spent per stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    /// Edge detection.
    #[serde(rename = "edges")]
    pub edges_ms: f64,
    /// Feature fitting.
    #[serde(rename = "features")]
    pub features_ms: f64,
    /// Configurations, invariants, rule evaluation (hypothesis generation).
    #[serde(rename = "indexing")]
    pub indexing_ms: f64,
    /// Verification and conflict resolution.
    #[serde(rename = "verification")]
    pub verification_ms: f64,
}

/// The outcome of recognising one image.
#[derive(Debug, Clone, Default)]
pub struct Recognition {
    /// Accepted detections, best first.
    pub detections: Vec<Detection>,
    /// Detections declined as ambiguous, in resolution order (not among
    /// `detections`).
    pub ambiguous: Vec<Ambiguity>,
    /// Hypotheses generated: (configuration, order, subrule) triples whose
    /// credibility is at or above the threshold.
    pub hypotheses: usize,
    /// Subrule evaluations made (the index avoids evaluating every rule).
    pub rule_evaluations: usize,
    /// Configurations measured in the image.
    pub configurations: usize,
    /// Hypotheses that went through full verification (the rest were
    /// duplicates of an instance already verified), and the poses
    /// completion proposed that did (see the verification module).
    pub verified: usize,
    /// Time per stage.
    pub timings: StageTimings,
    /// The image's edges (for overlays).
    pub edges: Option<Edges>,
    /// The image's features (for overlays).
    pub features: Option<Features>,
    /// What became of every hypothesis and candidate (with
    /// [`RecognitionParams::trace`]), for diagnosing misses and false positives.
    pub trace: Option<Trace>,
}

/// What became of one hypothesis in verification.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HypothesisOutcome {
    /// No homography could be estimated from the configuration correspondence.
    NoHomography,
    /// The homography turns the part over or gives it an implausible size.
    Implausible,
    /// Skipped: an instance of the part was already verified there.
    Duplicate,
    /// Verified, but its score stayed below the acceptance threshold.
    Rejected,
    /// Verified and accepted as a candidate (or merged into one).
    Candidate,
}

/// One hypothesis as traced through verification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TracedHypothesis {
    /// Part name.
    pub part: String,
    /// Credibility (Eq. 9).
    pub credibility: f64,
    /// Centre of the part under the initial homography, pixels (NaN without one).
    pub center: [f64; 2],
    /// Verification score (NaN when not verified; for a pose rejected
    /// early, an upper bound or an estimate below the acceptance threshold).
    pub score: f64,
    /// What became of it.
    pub outcome: HypothesisOutcome,
    /// The refined `image_from_model` of a verified hypothesis, row-major.
    pub homography: Option<[f64; 9]>,
}

/// One candidate as traced through conflict resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TracedCandidate {
    /// Part name.
    pub part: String,
    /// Centre, pixels.
    pub center: [f64; 2],
    /// Score before conflict resolution.
    pub score: f64,
    /// Score without the evidence claimed by detections accepted before it.
    pub rescored: f64,
    /// Whether it became a detection.
    pub accepted: bool,
    /// Why it did not (when its rescored evidence sufficed): the test that
    /// rejected it, e.g. `"duplicate"`, `"shorter part"`, `"textured face"`,
    /// `"side end"`, `"hole beyond end"`, `"hole seen in colour"`,
    /// `"foreshortening"`, or
    /// `"ambiguous"` (declined, see [`RecognitionParams::ambiguity_margin`]).
    #[serde(default)]
    pub rejected_by: Option<String>,
    /// Its `image_from_model`, row-major (as in [`Detection::homography`]).
    pub homography: [f64; 9],
    /// Its description gain, which orders conflict resolution: edge pixels
    /// explained, minus half the model contour predicted but unseen and not
    /// under a part seen whole, less the support borrowed from such a
    /// part's outline.
    #[serde(default)]
    pub gain: f64,
}

/// The fate of every hypothesis and candidate of one image.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Every hypothesis, in verification order.
    pub hypotheses: Vec<TracedHypothesis>,
    /// Every candidate, in conflict-resolution order.
    pub candidates: Vec<TracedCandidate>,
}

/// Parameters of recognition.
#[derive(Debug, Clone)]
pub struct RecognitionParams {
    /// Fuzzy membership (default) or the crisp-interval baseline.
    pub inference: Inference,
    /// Whether the colour antecedent of each subrule is evaluated.
    pub use_colour: bool,
    /// Hypotheses need at least this credibility (rules out only the very unlikely).
    pub credibility_threshold: f64,
    /// A detection needs at least this verification score.
    pub accept_score: f64,
    /// Weight of the contradiction penalty (collinear edges continuing beyond
    /// the model's line ends).
    pub contradiction_weight: f64,
    /// Grouping of features into configurations.
    pub grouping: GroupingParams,
    /// Keep edges and features in the result (for overlays).
    pub keep_intermediate: bool,
    /// Edge and feature extraction.
    pub features: FeatureParams,
    /// Plausible range of a part's image size relative to its reference
    /// view (square root of the area ratio). Not a projective invariant but
    /// a physical one: it rejects, say, a 14 mm ring of a printed background
    /// taken for a 64 mm tyre (the same invariants at a sixth of the size).
    pub scale_range: (f64, f64),
    /// Record what became of every hypothesis and candidate ([`Recognition::trace`]).
    pub trace: bool,
    /// A detection is declined as ambiguous when a candidate that lost to
    /// it in conflict resolution — of another part, or of the same part
    /// elsewhere (not a duplicate: outlines overlapping by at least 30 % but
    /// at most half, intersection over union), and passing every
    /// contradiction test — has a description gain within this fraction of
    /// the detection's: the image supports both about equally (a 5-hole
    /// slat at the seen end of a 7-hole one whose rest is hidden, a slat
    /// placed one hole off). Declined detections go to
    /// [`Recognition::ambiguous`] with their rival. 0 reports the better
    /// one always.
    pub ambiguity_margin: f64,
}

/// Default credibility threshold (`μ ≥ 0.1`: within ±2.15β on every antecedent).
pub const DEFAULT_CREDIBILITY_THRESHOLD: f64 = 0.1;
/// Default acceptance threshold of the verification score.
pub const DEFAULT_ACCEPT_SCORE: f64 = 0.45;

/// Default [`RecognitionParams::ambiguity_margin`]: 3 % of the gain.
pub const DEFAULT_AMBIGUITY_MARGIN: f64 = 0.03;

/// Default [`RecognitionParams::scale_range`]: a quarter to four times the reference view's size.
pub const DEFAULT_SCALE_RANGE: (f64, f64) = (0.25, 4.0);

impl Default for RecognitionParams {
    fn default() -> Self {
        RecognitionParams {
            inference: Inference::Fuzzy,
            use_colour: true,
            credibility_threshold: DEFAULT_CREDIBILITY_THRESHOLD,
            accept_score: DEFAULT_ACCEPT_SCORE,
            contradiction_weight: 1.0,
            grouping: GroupingParams::default(),
            keep_intermediate: false,
            features: FeatureParams::default(),
            scale_range: DEFAULT_SCALE_RANGE,
            trace: false,
            ambiguity_margin: DEFAULT_AMBIGUITY_MARGIN,
        }
    }
}

/// Milliseconds since `t`.
pub(crate) fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Checks an image is not empty.
pub(crate) fn check_image(image: &RgbImage) -> Result<()> {
    if image.width() == 0 || image.height() == 0 {
        return Err(RecognitionError::EmptyImage(image.width(), image.height()));
    }
    Ok(())
}
