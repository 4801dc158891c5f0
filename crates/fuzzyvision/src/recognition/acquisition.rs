//! Acquisition (offline learning): a part model and its fuzzy rules from views of the part alone, without pose labels.
//!
//! 1. Every view: edges, features, configurations and invariants.
//! 2. **Registration without pose labels.** A first reference view is chosen
//!    (of up to three candidates — the views at the quartiles of the feature
//!    count — the one the other views register to best); after a first
//!    correspondence (step 3) the views are registered again to the most
//!    frontal view, the one whose matches of the stable conics are roundest
//!    (circles on the part look round along the plane's normal, and such a
//!    view shows the least of the off-plane contours: side walls, hole walls).
//!    With fewer than `max(min_views, min_view_fraction · views)` registered
//!    views the part is not learnable. Each other view is
//!    registered to it by the recogniser's own machinery: the reference
//!    view's configurations become provisional subrules with wide bells
//!    (`β = max(8 %·|α|, 0.05)`), the view's configurations are indexed
//!    against them, and the best verified hypothesis gives
//!    `view_from_reference`. Views that do not register are left out.
//! 3. **Correspondence.** Through each registration the reference features
//!    are matched one-to-one to the view's features (3 px, 5°, closest pairs
//!    first), so an off-plane contour next to a top-face one (a side wall's
//!    bottom edge, a hole wall's far rim) cannot borrow its match. Features matched in at
//!    least half of the registered views are *stable*; the model keeps only
//!    those (clutter of the backgrounds falls away), in the reference
//!    view's image frame. Of two parallel stable lines within a few pixels
//!    of each other, the outer one (a side wall's foot or a shadow) is dropped.
//! 4. **Rules.** The stable features are grouped into configurations
//!    (canonical order, see [`super::configurations`]) — the paper's two
//!    kinds, then each conic no conic–three-line rule was learned for
//!    between two of the lines ([`super::configurations::group_two_lines`],
//!    the recogniser's fallback: a slat's middle holes) —; each configuration is
//!    measured in every view where all its features were matched, in the
//!    corresponding order. Configurations seen in fewer than
//!    `max(min_views, min_view_fraction · views)` views are dropped. Samples
//!    further than 3 MADs from the median are discarded; then α = mean,
//!    β = standard deviation with the floor `max(0.01, 5 %·|α|)`
//!    ([`crate::fuzzy::BetaFloor`]), and at least the invariant's spread
//!    under a 7 % error of each of its conics' sizes
//!    ([`size_error_floor`], [`LearnParams::size_error`]): the views agree
//!    better than a scene measures a hole (texture seen through it, its
//!    wall narrowing its opening), and pair invariants move steeply with it. The colour antecedent is learned the
//!    same way on the hue (circular mean and deviation, floor 6°) when the
//!    mean saturation is at least [`super::colour::SATURATED`], otherwise on
//!    the intensity (floor 8 grey levels).

use image::RgbImage;
use rayon::prelude::*;

use super::colour;
use super::configurations::{group, group_two_lines, Configuration, Primitives};
use super::model_base::{valid_name, ModelConfiguration, ModelLine, PartModel};
use super::verification::{match_model_exclusive, ImageEvidence, Recognizer};
use super::{check_image, GroupingParams, ModelBase, RecognitionError, RecognitionParams, Result};
use crate::edges::Edges;
use crate::features::{FeatureParams, Features};
use crate::fuzzy::{circular_mean_std_deg, Antecedent, BetaFloor, FuzzySet, Rule};
use crate::geometry::Homography;

/// Default [`LearnParams::size_error`].
pub const DEFAULT_SIZE_ERROR: f64 = 0.07;

/// Parameters of learning.
#[derive(Debug, Clone)]
pub struct LearnParams {
    /// Grouping of features into configurations.
    pub grouping: GroupingParams,
    /// A configuration must be seen in at least this fraction of the registered views.
    pub min_view_fraction: f64,
    /// … and in at least this many views (capped at the number of views).
    pub min_views: usize,
    /// A feature is stable when matched in at least this fraction of the registered views.
    pub stable_fraction: f64,
    /// Floor of the learned β of invariants.
    pub beta_floor: BetaFloor,
    /// Relative error of a conic's size as measured in a scene (texture
    /// seen through a hole, a hole's wall narrowing its opening, a partly
    /// hidden contour): each invariant's β is at least its spread when each
    /// conic of the configuration is scaled by `1 ± size_error`
    /// ([`size_error_floor`]); 0 switches this floor off.
    pub size_error: f64,
    /// A view registers when its best verification score reaches this.
    pub registration_score: f64,
    /// Learn colour antecedents.
    pub colour: bool,
    /// Edge and feature extraction.
    pub features: FeatureParams,
}

impl Default for LearnParams {
    fn default() -> Self {
        LearnParams {
            // No concentric completion: a part is learned from the contours
            // its clean views show (completion recovers those contours in
            // cluttered scenes; in views it only adds wall and shadow edges).
            grouping: GroupingParams {
                concentric_max_ratio: 0.0,
                ..GroupingParams::default()
            },
            min_view_fraction: 0.4,
            min_views: 2,
            stable_fraction: 0.5,
            beta_floor: BetaFloor::default(),
            size_error: DEFAULT_SIZE_ERROR,
            registration_score: 0.2,
            colour: true,
            features: FeatureParams::default(),
        }
    }
}

/// One learning view after edge and feature extraction.
#[derive(Debug, Clone)]
pub struct ViewFeatures {
    /// The image (for colour attributes), if available.
    pub image: Option<RgbImage>,
    /// Its edges.
    pub edges: Edges,
    /// Its features.
    pub features: Features,
}

/// Extracts edges and features of one image with the recogniser's parameters.
pub fn extract_view(image: &RgbImage, params: &FeatureParams) -> Result<ViewFeatures> {
    check_image(image)?;
    let (edges, features) = crate::features::extract(image, params)
        .map_err(|e| RecognitionError::Stage(format!("feature extraction: {e}")))?;
    Ok(ViewFeatures {
        image: Some(image.clone()),
        edges,
        features,
    })
}

/// Learns a part from views of it alone (see the module docs).
pub fn learn_part(name: &str, views: &[RgbImage], params: &LearnParams) -> Result<PartModel> {
    if views.is_empty() {
        return Err(RecognitionError::NoViews(name.to_string()));
    }
    if !valid_name(name) {
        return Err(RecognitionError::InvalidName(name.to_string()));
    }
    let vf: Vec<ViewFeatures> = views
        .par_iter()
        .map(|v| extract_view(v, &params.features))
        .collect::<Result<Vec<_>>>()?;
    learn_part_from_features(name, &vf, params)
}

/// A candidate reference view, the views registered to it, their total score.
type Registration = (usize, Vec<(usize, Homography)>, f64);
/// A view and, per reference conic and line, its matched feature.
type ViewMatches = (usize, Vec<Option<usize>>, Vec<Option<usize>>);

/// Learns a part from views whose features are already extracted.
pub fn learn_part_from_features(
    name: &str,
    views: &[ViewFeatures],
    params: &LearnParams,
) -> Result<PartModel> {
    if views.is_empty() {
        return Err(RecognitionError::NoViews(name.to_string()));
    }
    if !valid_name(name) {
        return Err(RecognitionError::InvalidName(name.to_string()));
    }
    let evs: Vec<ImageEvidence<'_>> = views
        .par_iter()
        .map(|v| ImageEvidence::new(v.image.as_ref(), &v.edges, &v.features, &params.grouping))
        .collect();
    let mut usable: Vec<usize> = (0..evs.len())
        .filter(|&i| !evs[i].measured.is_empty())
        .collect();
    if usable.is_empty() {
        return Err(RecognitionError::NoConfigurations(name.to_string()));
    }
    // first-pass reference candidates: the views at the quartiles of the
    // feature count (the most frontal view is chosen in a second pass, on
    // the part's own conics — a view's conics of background clutter would
    // mislead any choice made before correspondence)
    usable.sort_by_key(|&i| evs[i].prims.lines.len() + evs[i].prims.conics.len());
    let mut cands: Vec<usize> = [1, 2, 3]
        .iter()
        .map(|q| usable[(q * usable.len() / 4).min(usable.len() - 1)])
        .collect();
    cands.dedup();
    // Register every view to each candidate reference; keep the best reference.
    let regs: Vec<Registration> = cands
        .par_iter()
        .map(|&r| {
            let (regs, total) = register_all(name, r, &evs, params);
            (r, regs, total)
        })
        .collect();
    let (r, regs, _) = regs
        .into_iter()
        .max_by(|a, b| a.2.total_cmp(&b.2).then(b.0.cmp(&a.0)))
        .ok_or_else(|| RecognitionError::NoConfigurations(name.to_string()))?;
    // a part whose views cannot be put into correspondence has no stable
    // features: with a few registered views, background clutter would pass
    let need_registered = ((params.min_view_fraction * evs.len() as f64).ceil() as usize)
        .max(params.min_views.min(evs.len()))
        .max(1);
    if regs.len() < need_registered {
        return Err(RecognitionError::NoConfigurations(name.to_string()));
    }
    let (mut r, mut regs) = (r, regs);
    let (mut matches, mut stable_conics, mut stable_lines) = correspond(r, &regs, &evs, params);
    // Second pass: re-register to the most frontal view, judged on the
    // part's own (stable) conics — clutter does not count.
    if let Some(f) = most_frontal(&matches, &stable_conics, &evs) {
        if f != r {
            let (regs_f, _) = register_all(name, f, &evs, params);
            if regs_f.len() * 10 >= regs.len() * 9 {
                r = f;
                regs = regs_f;
                (matches, stable_conics, stable_lines) = correspond(r, &regs, &evs, params);
            }
        }
    }
    let ref_ev = &evs[r];
    let n_reg = regs.len();
    drop_outer_doubles(&mut stable_lines, &stable_conics, &ref_ev.prims);
    let stable = Primitives {
        lines: stable_lines
            .iter()
            .map(|&k| ref_ev.prims.lines[k])
            .collect(),
        conics: stable_conics
            .iter()
            .map(|&k| ref_ev.prims.conics[k])
            .collect(),
    };
    let need_views = ((params.min_view_fraction * n_reg as f64).ceil() as usize)
        .max(params.min_views.min(n_reg))
        .max(1);
    let mut learned: Vec<ModelConfiguration> = Vec::new();
    // first the paper's kinds; then each conic that no conic–three-line rule
    // was learned for, between two of its lines (the recogniser's fallback
    // for a conic nothing else made a hypothesis of: a slat's middle hole —
    // an end hole seen without its end looks the same and is hypothesised
    // as one, so its own rule would only double the hypotheses)
    for pass in 0..2 {
        let configs = if pass == 0 {
            group(&stable, &params.grouping)
        } else {
            let mut covered = vec![false; stable.conics.len()];
            for l in &learned {
                if let Configuration::ConicThreeLines { conic, .. } = l.configuration {
                    covered[conic] = true;
                }
            }
            let rest: Vec<usize> = (0..stable.conics.len()).filter(|&c| !covered[c]).collect();
            group_two_lines(&stable, &rest, &params.grouping)
        };
        for m in &configs {
            // the configuration in each registered view, in corresponding order
            let mut inv_samples: Vec<Vec<f64>> = Vec::new();
            let mut col_samples: Vec<colour::ColourSample> = Vec::new();
            for (v, cm, lm) in &matches {
                let mapped = match m.configuration {
                    Configuration::ConicThreeLines { conic, lines } => {
                        let c = cm[stable_conics[conic]];
                        let l: Option<Vec<usize>> =
                            lines.iter().map(|&li| lm[stable_lines[li]]).collect();
                        match (c, l) {
                            (Some(c), Some(l)) if l[0] != l[1] && l[1] != l[2] && l[0] != l[2] => {
                                Some(Configuration::ConicThreeLines {
                                    conic: c,
                                    lines: [l[0], l[1], l[2]],
                                })
                            }
                            _ => None,
                        }
                    }
                    Configuration::ConicTwoLines { conic, lines } => {
                        match (
                            cm[stable_conics[conic]],
                            lm[stable_lines[lines[0]]],
                            lm[stable_lines[lines[1]]],
                        ) {
                            (Some(c), Some(a), Some(b)) if a != b => {
                                Some(Configuration::ConicTwoLines {
                                    conic: c,
                                    lines: [a, b],
                                })
                            }
                            _ => None,
                        }
                    }
                    Configuration::ConicPair { conics } => {
                        match (cm[stable_conics[conics[0]]], cm[stable_conics[conics[1]]]) {
                            (Some(a), Some(b)) if a != b => {
                                Some(Configuration::ConicPair { conics: [a, b] })
                            }
                            _ => None,
                        }
                    }
                };
                let Some(cfg) = mapped else { continue };
                let Some(inv) = cfg.invariants(&evs[*v].prims) else {
                    continue;
                };
                inv_samples.push(inv);
                if let Some(img) = views[*v].image.as_ref() {
                    if let Some(c) =
                        colour::measure(img, &colour::sample_points(&cfg, &evs[*v].prims))
                    {
                        col_samples.push(c);
                    }
                }
            }
            if inv_samples.len() < need_views {
                continue;
            }
            let n = m.configuration.kind().invariant_count();
            let size_floor = size_error_floor(&m.configuration, &stable, params.size_error)
                .unwrap_or_else(|| vec![0.0; n]);
            let mut ants = Vec::with_capacity(n + 1);
            let mut ok = true;
            for d in 0..n {
                let xs: Vec<f64> = inv_samples.iter().map(|s| s[d]).collect();
                let xs = without_outliers(&xs);
                match FuzzySet::from_samples(&xs, params.beta_floor)
                    .and_then(|s| FuzzySet::bell(s.alpha, s.beta.max(size_floor[d])))
                {
                    Ok(s) => ants.push(Antecedent::linear(format!("inv{}", d + 1), s)),
                    Err(_) => ok = false,
                }
            }
            if !ok {
                continue;
            }
            if params.colour
                && col_samples.len() * 2 >= inv_samples.len()
                && !col_samples.is_empty()
            {
                if let Some(a) = colour_antecedent(&col_samples) {
                    ants.push(a);
                }
            }
            learned.push(ModelConfiguration {
                configuration: m.configuration,
                views_seen: inv_samples.len(),
                rule: Rule::new(ants, name),
            });
        }
    }
    if learned.is_empty() {
        return Err(RecognitionError::NoConfigurations(name.to_string()));
    }
    Ok(build_model(name, views.len(), r, &stable, learned))
}

/// The spread of a configuration's invariants under an error of its conics'
/// sizes: each conic in turn scaled by `1 − e` and `1 + e` (centre, shape and
/// the other features kept), the root mean square change of each invariant,
/// summed in quadrature over the conics. The invariants of a pair of
/// conics go nearly as the square of their distance over their sizes (two
/// slat holes) or steeply with their ratio of sizes (a rim's hole and outer
/// edge), so a few per cent of error in a hole's measured size moves them
/// by more than the views' spread; a tyre's two near edges or a conic with
/// three lines far from it hardly move. `None` when `e` is not positive or
/// the configuration is degenerate.
pub fn size_error_floor(cfg: &Configuration, prims: &Primitives, e: f64) -> Option<Vec<f64>> {
    if !(e.is_finite() && e > 0.0 && e < 0.5) {
        return None;
    }
    let base = cfg.invariants(prims)?;
    let conics = cfg.conics();
    let mut acc = vec![0.0; base.len()];
    let mut p = prims.clone();
    for &ci in conics {
        let el = prims.conics.get(ci)?.ellipse;
        for f in [1.0 - e, 1.0 + e] {
            let scaled = crate::geometry::Ellipse::new(
                el.center,
                el.semi_axes[0] * f,
                el.semi_axes[1] * f,
                el.angle_rad,
            )
            .ok()?;
            p.conics[ci] = super::configurations::Conic::new(scaled);
            let inv = cfg.invariants(&p)?;
            for (a, (x, y)) in acc.iter_mut().zip(inv.iter().zip(&base)) {
                *a += 0.5 * (x - y).powi(2);
            }
        }
        p.conics[ci] = prims.conics[ci];
    }
    Some(acc.into_iter().map(f64::sqrt).collect())
}

fn colour_antecedent(samples: &[colour::ColourSample]) -> Option<Antecedent> {
    let n = samples.len() as f64;
    let sat = samples.iter().map(|c| c.saturation).sum::<f64>() / n;
    if sat >= colour::SATURATED {
        let hues: Vec<f64> = samples.iter().map(|c| c.hue_deg).collect();
        let (m, s) = circular_mean_std_deg(&hues, None)?;
        Some(Antecedent::circular_deg(
            "hue",
            FuzzySet::bell(m, s.max(6.0)).ok()?,
        ))
    } else {
        let xs: Vec<f64> = samples.iter().map(|c| c.intensity).collect();
        let s = FuzzySet::from_samples(&xs, BetaFloor { abs: 8.0, rel: 0.0 }).ok()?;
        Some(Antecedent::linear("intensity", s))
    }
}

/// Largest distance between two parallel contours taken for one edge seen
/// twice (the top face's edge and the foot of its side wall, or a shadow), px.
const DOUBLE_CONTOUR_PX: f64 = 6.0;

/// Of two stable lines that run parallel (within 5°), overlap and lie within
/// [`DOUBLE_CONTOUR_PX`] of each other, drops the one farther from the
/// features' centre: seen from above, the foot of a side wall and a cast
/// shadow lie outside the top face's edge, and they are not on the part's
/// plane (their place relative to it changes with the viewpoint and light).
fn drop_outer_doubles(lines: &mut Vec<usize>, conics: &[usize], prims: &Primitives) {
    let mut pts: Vec<[f64; 2]> = lines.iter().map(|&k| prims.lines[k].midpoint()).collect();
    pts.extend(conics.iter().map(|&k| prims.conics[k].ellipse.center));
    if pts.is_empty() {
        return;
    }
    let n = pts.len() as f64;
    let c = pts
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let mut drop = vec![false; lines.len()];
    for i in 0..lines.len() {
        for j in 0..lines.len() {
            if i == j || drop[i] || drop[j] {
                continue;
            }
            let (a, b) = (&prims.lines[lines[i]], &prims.lines[lines[j]]);
            let mut da = (a.angle_rad() - b.angle_rad()).abs();
            if da > std::f64::consts::FRAC_PI_2 {
                da = std::f64::consts::PI - da;
            }
            if da > 5f64.to_radians() {
                continue;
            }
            // distance of b's endpoints from a's line, and overlap along a
            let off = |p: [f64; 2]| a.line[0] * p[0] + a.line[1] * p[1] + a.line[2];
            let (d0, d1) = (off(b.p0), off(b.p1));
            if d0.abs().max(d1.abs()) > DOUBLE_CONTOUR_PX || d0 * d1 < 0.0 && b.length > a.length {
                continue;
            }
            let t = |p: [f64; 2]| {
                ((p[0] - a.p0[0]) * (a.p1[0] - a.p0[0]) + (p[1] - a.p0[1]) * (a.p1[1] - a.p0[1]))
                    / a.length
            };
            let (t0, t1) = (t(b.p0), t(b.p1));
            if t0.max(t1) <= 0.0 || t0.min(t1) >= a.length {
                continue;
            }
            // the outer one goes
            let da_c = off(c).abs();
            let db_c = {
                let o = |p: [f64; 2]| b.line[0] * p[0] + b.line[1] * p[1] + b.line[2];
                o(c).abs()
            };
            if db_c > da_c {
                drop[j] = true;
            } else {
                drop[i] = true;
            }
        }
    }
    let mut k = 0;
    lines.retain(|_| {
        k += 1;
        !drop[k - 1]
    });
}

/// Puts the registered views into correspondence with reference view `r`
/// (one-to-one feature matching through each registration); returns the
/// matches per view and the reference's stable conics and lines (matched in
/// at least `stable_fraction` of the registered views).
fn correspond(
    r: usize,
    regs: &[(usize, Homography)],
    evs: &[ImageEvidence<'_>],
    params: &LearnParams,
) -> (Vec<ViewMatches>, Vec<usize>, Vec<usize>) {
    let ref_ev = &evs[r];
    let matches: Vec<ViewMatches> = regs
        .iter()
        .map(|(v, h)| {
            if *v == r {
                let c = (0..ref_ev.prims.conics.len()).map(Some).collect();
                let l = (0..ref_ev.prims.lines.len()).map(Some).collect();
                (*v, c, l)
            } else {
                let (c, l) = match_model_exclusive(h, &ref_ev.prims, &evs[*v], 3.0, 5.0);
                (*v, c, l)
            }
        })
        .collect();
    let need_stable = ((params.stable_fraction * regs.len() as f64).ceil() as usize).max(1);
    let stable_conics: Vec<usize> = (0..ref_ev.prims.conics.len())
        .filter(|&k| matches.iter().filter(|m| m.1[k].is_some()).count() >= need_stable)
        .collect();
    let stable_lines: Vec<usize> = (0..ref_ev.prims.lines.len())
        .filter(|&k| matches.iter().filter(|m| m.2[k].is_some()).count() >= need_stable)
        .collect();
    (matches, stable_conics, stable_lines)
}

/// The registered view that shows the part most frontally: the highest
/// median minor-to-major axis ratio of its matches of the stable conics
/// (circles on the part look roundest along the plane's normal), among the
/// views where at least 80 % of the stable conics were matched.
fn most_frontal(
    matches: &[ViewMatches],
    stable_conics: &[usize],
    evs: &[ImageEvidence<'_>],
) -> Option<usize> {
    if stable_conics.is_empty() {
        return None;
    }
    let mut best: Option<(f64, usize)> = None;
    for (v, cm, _) in matches {
        let mut r: Vec<f64> = stable_conics
            .iter()
            .filter_map(|&k| cm[k])
            .map(|i| {
                let e = &evs[*v].prims.conics[i].ellipse;
                e.semi_axes[1] / e.semi_axes[0].max(1e-12)
            })
            .collect();
        if r.len() * 5 < stable_conics.len() * 4 {
            continue;
        }
        r.sort_by(f64::total_cmp);
        let m = r[r.len() / 2];
        if best.is_none_or(|b| m > b.0) {
            best = Some((m, *v));
        }
    }
    best.map(|b| b.1)
}

/// Drops samples further than 3 median absolute deviations from the median
/// (only with at least 5 samples and a non-zero MAD).
fn without_outliers(xs: &[f64]) -> Vec<f64> {
    if xs.len() < 5 {
        return xs.to_vec();
    }
    let med = colour::median(&mut xs.to_vec());
    let mut dev: Vec<f64> = xs.iter().map(|x| (x - med).abs()).collect();
    let mad = colour::median(&mut dev) * 1.4826;
    if mad.is_nan() || mad <= 0.0 {
        return xs.to_vec();
    }
    xs.iter()
        .copied()
        .filter(|x| (x - med).abs() <= 3.0 * mad)
        .collect()
}

/// Registers every view to reference view `r`; returns the registered views
/// (with `view_from_reference`, the reference itself with the identity) and
/// the sum of their scores.
fn register_all(
    name: &str,
    r: usize,
    evs: &[ImageEvidence<'_>],
    params: &LearnParams,
) -> (Vec<(usize, Homography)>, f64) {
    let ref_ev = &evs[r];
    let Some(pseudo) = pseudo_part(name, &ref_ev.prims, &params.grouping) else {
        return (vec![(r, Homography::identity())], 0.0);
    };
    let mut mb = ModelBase::new();
    mb.upsert(pseudo);
    let rec = Recognizer::new(mb);
    let rp = RecognitionParams {
        use_colour: false,
        accept_score: params.registration_score,
        contradiction_weight: 0.0,
        grouping: params.grouping.clone(),
        ..RecognitionParams::default()
    };
    let mut out = vec![(r, Homography::identity())];
    let mut total = 1.0;
    for (v, ev) in evs.iter().enumerate() {
        if v == r || ev.measured.is_empty() {
            continue;
        }
        let (hyps, _) = rec.hypotheses(ev, &rp);
        let (cands, _) = rec.verify(ev, &hyps, &rp);
        if let Some(best) = cands.iter().max_by(|a, b| a.score.total_cmp(&b.score)) {
            out.push((v, best.h));
            total += best.score;
        }
    }
    (out, total)
}

/// A provisional part made of all the features of one view, with wide bells.
fn pseudo_part(name: &str, prims: &Primitives, grouping: &GroupingParams) -> Option<PartModel> {
    let configs = group(prims, grouping);
    let learned: Vec<ModelConfiguration> = configs
        .iter()
        .filter_map(|m| {
            let ants: Option<Vec<Antecedent>> = m
                .invariants
                .iter()
                .enumerate()
                .map(|(d, &a)| {
                    FuzzySet::bell(a, (0.08 * a.abs()).max(0.05))
                        .ok()
                        .map(|s| Antecedent::linear(format!("inv{}", d + 1), s))
                })
                .collect();
            Some(ModelConfiguration {
                configuration: m.configuration,
                views_seen: 1,
                rule: Rule::new(ants?, name),
            })
        })
        .collect();
    if learned.is_empty() {
        return None;
    }
    Some(build_model(name, 1, 0, prims, learned))
}

fn build_model(
    name: &str,
    views: usize,
    reference_view: usize,
    prims: &Primitives,
    configurations: Vec<ModelConfiguration>,
) -> PartModel {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for l in &prims.lines {
        pts.push(l.p0);
        pts.push(l.p1);
    }
    for c in &prims.conics {
        for k in 0..16 {
            pts.push(c.ellipse.point_at(k as f64 * std::f64::consts::TAU / 16.0));
        }
    }
    let mut outline = convex_hull(&pts);
    if outline.len() < 3 {
        // degenerate (e.g. one line): a thin box around the points
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in &pts {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        outline = vec![
            [x0 - 1.0, y0 - 1.0],
            [x1 + 1.0, y0 - 1.0],
            [x1 + 1.0, y1 + 1.0],
            [x0 - 1.0, y1 + 1.0],
        ];
    }
    let center = polygon_centroid(&outline);
    let axis_deg = prims
        .lines
        .iter()
        .max_by(|a, b| a.length.total_cmp(&b.length))
        .map(|l| l.angle_rad())
        .or_else(|| {
            prims
                .conics
                .iter()
                .max_by(|a, b| a.size().total_cmp(&b.size()))
                .map(|c| c.ellipse.angle_rad)
        })
        .unwrap_or(0.0)
        .to_degrees();
    PartModel {
        name: name.to_string(),
        views,
        reference_view,
        lines: prims
            .lines
            .iter()
            .map(|l| ModelLine { p0: l.p0, p1: l.p1 })
            .collect(),
        ellipses: prims.conics.iter().map(|c| c.ellipse).collect(),
        outline,
        center,
        axis_deg,
        configurations,
    }
}

/// Convex hull (counter-clockwise on screen with y down means clockwise in
/// maths orientation; the order is consistent, the direction irrelevant).
pub(crate) fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points
        .iter()
        .copied()
        .filter(|q| q[0].is_finite() && q[1].is_finite())
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    hull
}

fn polygon_centroid(p: &[[f64; 2]]) -> [f64; 2] {
    let n = p.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (u, v) = (p[i], p[(i + 1) % n]);
        let c = u[0] * v[1] - v[0] * u[1];
        a += c;
        cx += (u[0] + v[0]) * c;
        cy += (u[1] + v[1]) * c;
    }
    if a.abs() < 1e-12 {
        let m = p.iter().fold([0.0, 0.0], |s, q| [s[0] + q[0], s[1] + q[1]]);
        return [m[0] / n.max(1) as f64, m[1] / n.max(1) as f64];
    }
    [cx / (3.0 * a), cy / (3.0 * a)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_error_floor_is_wide_for_hole_pairs_and_narrow_for_a_tyre() {
        use super::super::configurations::Conic;
        use crate::geometry::Ellipse;
        let circle = |x: f64, r: f64| Conic::new(Ellipse::new([x, 100.0], r, r, 0.0).unwrap());
        let pair = Configuration::ConicPair { conics: [0, 1] };
        let rel = |prims: &Primitives| {
            let base = pair.invariants(prims).unwrap();
            let f = size_error_floor(&pair, prims, 0.05).unwrap();
            f.iter()
                .zip(&base)
                .map(|(f, a)| f / a.abs())
                .collect::<Vec<_>>()
        };
        // two slat holes (radius 6.7 px, 45 px apart): 5 % of size moves
        // the invariants by more than the 5 % relative floor
        let holes = Primitives {
            lines: Vec::new(),
            conics: vec![circle(100.0, 6.7), circle(145.0, 6.7)],
        };
        assert!(rel(&holes).iter().all(|&r| r > 0.06), "{:?}", rel(&holes));
        // a tyre's two edges (ratio 1.5): hardly at all
        let tyre = Primitives {
            lines: Vec::new(),
            conics: vec![circle(100.0, 20.0), circle(100.0, 30.0)],
        };
        assert!(rel(&tyre).iter().all(|&r| r < 0.04), "{:?}", rel(&tyre));
        // the prims are left as they were; no error, no floor
        assert_eq!(holes.conics[0], circle(100.0, 6.7));
        assert!(size_error_floor(&pair, &holes, 0.0).is_none());
        assert!(size_error_floor(&pair, &holes, f64::NAN).is_none());
        // a degenerate configuration (the same conic twice) has none
        let same = Configuration::ConicPair { conics: [0, 0] };
        assert!(size_error_floor(&same, &holes, 0.05).is_none());
    }

    #[test]
    fn hull_and_centroid_of_a_square() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 1.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 0.0],
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        let c = polygon_centroid(&h);
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_outer_of_two_close_parallel_lines_is_dropped() {
        use super::super::configurations::{Conic, Segment};
        use crate::geometry::Ellipse;
        // a slat's top edge at y = 0, the foot of its side wall 4 px outside
        // (y = -4), the other side at y = 40, a hole in the middle
        let prims = Primitives {
            lines: vec![
                Segment::new([0.0, 0.0], [100.0, 0.0]).unwrap(),
                Segment::new([60.0, -4.0], [95.0, -4.5]).unwrap(),
                Segment::new([100.0, 40.0], [0.0, 40.0]).unwrap(),
                // parallel but far: kept
                Segment::new([0.0, -20.0], [100.0, -20.0]).unwrap(),
            ],
            conics: vec![Conic::new(
                Ellipse::new([50.0, 20.0], 6.0, 6.0, 0.0).unwrap(),
            )],
        };
        let mut lines = vec![0, 1, 2, 3];
        drop_outer_doubles(&mut lines, &[0], &prims);
        assert_eq!(lines, vec![0, 2, 3]);
        // the inner one is kept whichever comes first
        let mut lines = vec![1, 0, 2];
        drop_outer_doubles(&mut lines, &[0], &prims);
        assert_eq!(lines, vec![0, 2]);
    }

    #[test]
    fn outliers_are_dropped_before_mean_and_std() {
        let xs = [1.0, 1.01, 0.99, 1.02, 0.98, 1.0, 7.0];
        let kept = without_outliers(&xs);
        assert_eq!(kept.len(), 6);
        assert_eq!(without_outliers(&[1.0, 9.0]).len(), 2);
    }
}
