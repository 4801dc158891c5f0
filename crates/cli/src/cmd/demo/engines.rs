//! The two plug-in points of the run: the scene recogniser (`fuzzyvision::recognition`)
//! and the fine-positioning controller (`fuzzyvision::positioning`), with their
//! learning from the simulator. Everything else in the demo talks to these types only.

use anyhow::Context;
use fuzzyvision::edges::Edges;
use fuzzyvision::features::Features;
use fuzzyvision::positioning::model::FineStage;
use fuzzyvision::positioning::plan::FinePlan;
use fuzzyvision::positioning::{
    plan, Offset, PlanParams, PositioningModel, PositioningParams, Preprocess, TrainingSample,
};
use fuzzyvision::recognition::{
    learn_part, Ambiguity, Detection, LearnParams, ModelBase, RecognitionParams, Recognizer,
};
use fuzzyvision::robot::{HandEye, SeenPart};
use fuzzyvision_sim::camera::{HAND_VIEW_MM, HAND_WIDTH};
use fuzzyvision_sim::{render_hand_view, HandShot, Light, Part, TablePose};
use image::RgbImage;
use indicatif::ProgressBar;
use rayon::prelude::*;

/// What the recogniser saw in one scene image.
pub struct SceneView {
    /// Accepted detections, as the recogniser reports them.
    pub detections: Vec<Detection>,
    /// Detections declined as ambiguous, with their rivals.
    pub ambiguous: Vec<Ambiguity>,
    /// The detections, then the declined ones, as the robot side needs
    /// them: the first [`SceneView::targets`] may be chosen as targets, and
    /// all of them are obstacles (a part is there, whichever of two it is).
    pub parts: Vec<SeenPart>,
    /// Edges (kept for the report panels and the stacking evidence).
    pub edges: Option<Edges>,
    /// Fitted features (for the report panels).
    pub features: Option<Features>,
    /// Hypotheses generated.
    pub hypotheses: usize,
    /// Time per recognition stage, ms.
    pub timings_ms: [(&'static str, f64); 4],
}

impl SceneView {
    /// The parts that may be chosen as targets: the detections, not the
    /// declined ones.
    pub fn targets(&self) -> &[SeenPart] {
        &self.parts[..self.detections.len()]
    }
}

/// Plug-in point 1: the Fuzzy Invariant Indexing recogniser over a model base.
pub struct SceneRecogniser {
    recognizer: Recognizer,
    params: RecognitionParams,
}

impl SceneRecogniser {
    /// A recogniser over `model` with the recogniser's default parameters.
    pub fn new(model: ModelBase) -> SceneRecogniser {
        let params = RecognitionParams {
            keep_intermediate: true,
            ..RecognitionParams::default()
        };
        SceneRecogniser {
            recognizer: Recognizer::new(model),
            params,
        }
    }

    /// The same with detections declined as ambiguous at `margin` (see
    /// `RecognitionParams::ambiguity_margin`).
    pub fn with_ambiguity_margin(mut self, margin: f64) -> SceneRecogniser {
        self.params.ambiguity_margin = margin;
        self
    }

    /// The names of the parts it knows.
    pub fn parts(&self) -> Vec<String> {
        self.recognizer
            .model()
            .parts
            .iter()
            .map(|p| p.name.clone())
            .collect()
    }

    /// Whether it knows `part`.
    pub fn knows(&self, part: &str) -> bool {
        self.recognizer.model().part(part).is_some()
    }

    /// The learned rules of `part`, one per line in the paper's form.
    pub fn rules_of(&self, part: &str) -> Vec<String> {
        self.recognizer
            .model()
            .part(part)
            .map(|p| {
                p.configurations
                    .iter()
                    .map(|c| c.rule.to_string())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Recognises the known parts in a scene image.
    pub fn recognise(&self, image: &RgbImage) -> anyhow::Result<SceneView> {
        let r = self.recognizer.recognize(image, &self.params)?;
        let seen = |d: &Detection| SeenPart {
            part: d.part.clone(),
            center_px: d.center,
            angle_deg: d.angle_deg,
            outline_px: d.outline.clone(),
            score: d.score,
        };
        let parts = r
            .detections
            .iter()
            .chain(r.ambiguous.iter().map(|a| &a.detection))
            .map(seen)
            .collect();
        let t = r.timings;
        Ok(SceneView {
            parts,
            hypotheses: r.hypotheses,
            timings_ms: [
                ("edges", t.edges_ms),
                ("features", t.features_ms),
                ("indexing", t.indexing_ms),
                ("verification", t.verification_ms),
            ],
            detections: r.detections,
            ambiguous: r.ambiguous,
            edges: r.edges,
            features: r.features,
        })
    }
}

/// Learns a model base of `parts` from `views` simulated views each (the
/// same views as `learn-catalogue`). Parts the method cannot index (no
/// configuration in their views) are skipped and returned by name.
pub fn learn_model_base(
    parts: &[&'static Part],
    views: usize,
    seed: u64,
    bar: &ProgressBar,
) -> anyhow::Result<(ModelBase, Vec<String>)> {
    let learned: Vec<(String, anyhow::Result<_>)> = parts
        .par_iter()
        .map(|p| {
            let r = crate::cmd::recognize::learning_views(p.name, views, seed)
                .and_then(|v| Ok(learn_part(p.name, &v, &LearnParams::default())?));
            bar.inc(1);
            (p.name.to_string(), r)
        })
        .collect();
    let mut mb = ModelBase::new();
    let mut skipped = Vec::new();
    for (name, r) in learned {
        match r {
            Ok(m) => mb.upsert(m),
            Err(e) => {
                skipped.push(format!("{name} ({e:#})"));
            }
        }
    }
    if mb.parts.is_empty() {
        anyhow::bail!("no part could be learned: {}", skipped.join("; "));
    }
    Ok((mb, skipped))
}

/// Plug-in point 2: a calibration-free fine-positioning controller of one part.
pub struct FinePositioner {
    model: PositioningModel,
    hand_eye: HandEye,
}

impl FinePositioner {
    /// Wraps a trained model and the hand-eye map learned from the same images.
    pub fn new(model: PositioningModel, hand_eye: HandEye) -> FinePositioner {
        FinePositioner { model, hand_eye }
    }

    /// The trained model.
    pub fn model(&self) -> &PositioningModel {
        &self.model
    }

    /// The hand camera's view of the gripper frame (for clipping).
    pub fn hand_eye(&self) -> &HandEye {
        &self.hand_eye
    }

    /// The estimated gripper offset from the optimal grasp pose, from one
    /// hand-camera image (the part's position in the image, if known).
    pub fn estimate(
        &self,
        image: &RgbImage,
        part_px: Option<(f64, f64)>,
    ) -> anyhow::Result<Offset> {
        Ok(self.model.predict_with_position(image, part_px)?)
    }
}

/// The positioning parameters the demo trains with: the recommended
/// configuration (saturation foreground, located-position translation) with
/// the near-optimum fine stage — the one `grasp simulate` measures in Table 2.
///
/// The clip disk around the located part covers the whole part (its
/// bounding box's half-diagonal as the hand camera sees it, plus 12 px):
/// with a disk shorter than the part (a slat is ~136 px long) the re-centred
/// centroid is neutral along the part's axis and shifts by pixels for
/// sub-pixel differences between the image and the training images.
pub fn positioning_params(part: &Part) -> PositioningParams {
    let recommended = PositioningModel::recommended(part.symmetry_deg);
    let b = part.bbox_mm();
    let px_per_mm = HAND_WIDTH as f64 / HAND_VIEW_MM;
    let half_diagonal_px = 0.5 * (b[2] - b[0]).hypot(b[3] - b[1]) * px_per_mm;
    let preprocess = Preprocess {
        clip_radius_px: Some((half_diagonal_px + 12.0).round().max(40.0)),
        ..recommended.preprocess.clone()
    };
    recommended.preprocess(preprocess).fine(Some(FineStage {
        range_mm: 3.0,
        angle_range_deg: 6.0,
        components: Some(4),
    }))
}

/// The training plan the demo uses for a part: the paper's plan plus the
/// dense near-optimum grid of the fine stage and 100 mixed poses.
pub fn plan_params(part: &Part) -> PlanParams {
    let mut p = PlanParams::new(part.symmetry_deg);
    let b = part.bbox_mm();
    p.long_part = (b[2] - b[0]).max(b[3] - b[1]) > 60.0;
    p.fine = Some(FinePlan::default());
    p.mixed = 100;
    p
}

/// Trains the fine-positioning controller of `part` from simulated hand
/// images at the plan's known offsets (the part alone, optimal light).
pub fn train_positioner(
    part: &'static Part,
    seed: u64,
    bar: &ProgressBar,
) -> anyhow::Result<FinePositioner> {
    let poses = plan(&plan_params(part)).context("training plan")?;
    bar.set_length(poses.len() as u64 + 1);
    let shot = HandShot::new(part.name)?;
    let (world, _) = shot.world()?;
    let samples: Vec<TrainingSample> = poses
        .par_iter()
        .enumerate()
        .map(|(i, o)| {
            let image = render_hand_view(
                &world,
                TablePose::new(o.x_mm, o.y_mm, o.angle_deg),
                Light::Optimal,
                seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
            )?;
            bar.inc(1);
            Ok(TrainingSample {
                image,
                offset: *o,
                part_px: None,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let model = positioning_params(part)
        .fit(&samples)
        .with_context(|| format!("training the {} controller", part.name))?;
    // the hand-eye map from the same images: the located part centre in each
    // image against the part's position in the gripper frame
    let pairs: Vec<([f64; 2], [f64; 2])> = samples
        .iter()
        .map(|t| {
            let g = TablePose::new(t.offset.x_mm, t.offset.y_mm, t.offset.angle_deg);
            let (u, v) = model.preprocess().locate(&t.image);
            (g.apply_inverse([0.0, 0.0]), [u, v])
        })
        .collect();
    let hand_eye =
        HandEye::fit(&pairs).context("learning the hand camera's view from the training images")?;
    bar.inc(1);
    Ok(FinePositioner::new(model, hand_eye))
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyvision_sim::{render_scene, Instance, Scene};

    #[test]
    fn a_detection_declined_as_ambiguous_is_listed_after_the_targets() {
        // the nut learned twice, as "nut" and "twin": the one nut in the
        // scene is ambiguous, an obstacle for the robot but no target
        let views = crate::cmd::recognize::learning_views("nut", 6, 3).unwrap();
        let mut mb = ModelBase::new();
        for name in ["nut", "twin"] {
            mb.upsert(learn_part(name, &views, &LearnParams::default()).unwrap());
        }
        let mut scene = Scene::empty(9);
        scene
            .instances
            .push(Instance::new("nut", TablePose::new(5.0, -5.0, 15.0)).unwrap());
        let image = render_scene(&scene).unwrap().image;
        let recogniser = SceneRecogniser::new(mb);
        let view = recogniser.recognise(&image).unwrap();
        assert!(view.targets().is_empty());
        assert_eq!(view.ambiguous.len(), 1);
        assert_eq!(view.parts.len(), 1);
        assert_eq!(view.parts[0].part, view.ambiguous[0].detection.part);
        // with no margin (`demo --ambiguity-margin 0`) it is a target
        let view = recogniser
            .with_ambiguity_margin(0.0)
            .recognise(&image)
            .unwrap();
        assert_eq!(view.targets().len(), 1);
        assert!(view.ambiguous.is_empty());
    }
}
