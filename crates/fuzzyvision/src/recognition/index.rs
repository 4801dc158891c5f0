//! An index over invariant space, so that hypothesis generation evaluates only the subrules near a measured invariant vector.
//!
//! Each configuration kind has its own grid over the invariants transformed
//! by `asinh` (monotone, linear near 0 and logarithmic for large values, so
//! one cell width suits invariants of any magnitude). A subrule is entered in
//! every cell its box `α ± reach·β` touches (per invariant antecedent); a
//! query evaluates the subrules of the one cell holding the measured vector.
//! With `reach = 3` the index is exact for any credibility threshold
//! `≥ exp(−4.5) ≈ 0.011` and any crisp interval `α ± kβ` with `k ≤ 3`:
//! every subrule that could pass is in the cell. Subrules whose box would
//! cover more than [`MAX_CELLS_PER_RULE`] cells are kept in a short list that
//! every query evaluates.

use crate::geometry::floor_i32;
use std::collections::HashMap;

use super::configurations::ConfigKind;
use super::model_base::ModelBase;

/// Cell width in `asinh(invariant)` units.
pub const CELL_WIDTH: f64 = 0.1;
/// Box half-width in units of β.
pub const REACH_BETA: f64 = 3.0;
/// Largest number of cells one subrule is entered in.
pub const MAX_CELLS_PER_RULE: usize = 20_000;

/// One indexed subrule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry {
    /// Index of the part in the model base.
    pub part: usize,
    /// Index of the configuration in the part.
    pub config: usize,
}

#[derive(Debug, Default, Clone)]
struct KindIndex {
    cells: HashMap<[i32; 3], Vec<u32>>,
    wide: Vec<u32>,
}

/// The invariant-space index of a model base.
#[derive(Debug, Default, Clone)]
pub struct RuleIndex {
    entries: Vec<Entry>,
    three_lines: KindIndex,
    pair: KindIndex,
    two_lines: KindIndex,
}

fn cell_of(u: f64) -> i32 {
    floor_i32(u.asinh() / CELL_WIDTH).clamp(-1_000_000, 1_000_000)
}

impl RuleIndex {
    /// Indexes every subrule of the model base.
    pub fn new(model: &ModelBase) -> RuleIndex {
        let mut idx = RuleIndex::default();
        for (pi, p) in model.parts.iter().enumerate() {
            for (ci, c) in p.configurations.iter().enumerate() {
                let kind = c.configuration.kind();
                let n = kind.invariant_count();
                let id = idx.entries.len() as u32;
                idx.entries.push(Entry {
                    part: pi,
                    config: ci,
                });
                let mut lo = [0i32; 3];
                let mut hi = [0i32; 3];
                let mut cells = 1usize;
                for d in 0..n {
                    let s = &c.rule.antecedents[d].set;
                    lo[d] = cell_of(s.alpha - REACH_BETA * s.beta);
                    hi[d] = cell_of(s.alpha + REACH_BETA * s.beta);
                    cells = cells.saturating_mul((hi[d] - lo[d] + 1) as usize);
                }
                let k = idx.kind_mut(kind);
                if cells > MAX_CELLS_PER_RULE {
                    k.wide.push(id);
                    continue;
                }
                let (h1, h2) = match n {
                    3 => (hi[1], hi[2]),
                    2 => (hi[1], 0),
                    _ => (0, 0),
                };
                for a in lo[0]..=hi[0] {
                    for b in lo[1]..=h1 {
                        for c3 in lo[2]..=h2 {
                            k.cells.entry([a, b, c3]).or_default().push(id);
                        }
                    }
                }
            }
        }
        idx
    }

    fn kind_mut(&mut self, kind: ConfigKind) -> &mut KindIndex {
        match kind {
            ConfigKind::ConicThreeLines => &mut self.three_lines,
            ConfigKind::ConicPair => &mut self.pair,
            ConfigKind::ConicTwoLines => &mut self.two_lines,
        }
    }

    fn kind(&self, kind: ConfigKind) -> &KindIndex {
        match kind {
            ConfigKind::ConicThreeLines => &self.three_lines,
            ConfigKind::ConicPair => &self.pair,
            ConfigKind::ConicTwoLines => &self.two_lines,
        }
    }

    /// The indexed subrules.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// Subrules that may match invariants `inv` (the first
    /// `kind.invariant_count()` values are used).
    pub fn query(&self, kind: ConfigKind, inv: &[f64]) -> impl Iterator<Item = Entry> + '_ {
        let k = self.kind(kind);
        let key = match kind.invariant_count() {
            3 => [cell_of(inv[0]), cell_of(inv[1]), cell_of(inv[2])],
            2 => [cell_of(inv[0]), cell_of(inv[1]), 0],
            _ => [cell_of(inv[0]), 0, 0],
        };
        let finite = inv[..kind.invariant_count()].iter().all(|v| v.is_finite());
        let cell: &[u32] = if finite {
            k.cells.get(&key).map_or(&[], |v| v.as_slice())
        } else {
            &[]
        };
        cell.iter()
            .chain(k.wide.iter())
            .map(move |&id| self.entries[id as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::super::model_base::tests::toy_part;
    use super::*;
    use crate::fuzzy::{FuzzySet, Inference};

    #[test]
    fn query_finds_every_rule_that_can_pass_and_few_others() {
        let mut mb = ModelBase::new();
        // 200 parts with one rule each, spread over invariant space
        for i in 0..200 {
            let mut p = toy_part(&format!("p{i}"));
            let r = &mut p.configurations[0].rule;
            for (d, a) in r.antecedents.iter_mut().take(3).enumerate() {
                let alpha = -3.0 + 0.03 * i as f64 + d as f64;
                a.set = FuzzySet::bell(alpha, 0.02 + 0.0005 * i as f64).unwrap();
            }
            mb.upsert(p);
        }
        let idx = RuleIndex::new(&mb);
        let mut evaluated = 0usize;
        let mut tried = 0usize;
        for q in 0..500 {
            let base = -3.0 + 0.013 * q as f64;
            let inv = [base, base + 1.0 + 0.001 * (q % 7) as f64, base + 2.0];
            let found: Vec<Entry> = idx.query(ConfigKind::ConicThreeLines, &inv).collect();
            evaluated += found.len();
            tried += mb.parts.len();
            for (pi, p) in mb.parts.iter().enumerate() {
                let mu = p.configurations[0]
                    .rule
                    .evaluate_prefix(&inv, Inference::Fuzzy);
                if mu >= 0.02 {
                    assert!(
                        found.iter().any(|e| e.part == pi),
                        "rule {pi} (mu {mu}) missed for {inv:?}"
                    );
                }
            }
        }
        assert!(
            evaluated * 10 < tried,
            "index evaluates {evaluated} of {tried}"
        );
        assert_eq!(
            idx.query(ConfigKind::ConicThreeLines, &[f64::NAN, 0.0, 0.0])
                .count(),
            0
        );
        assert_eq!(idx.query(ConfigKind::ConicPair, &[0.0, 0.0]).count(), 0);
    }
}
