//! Cells of two measures: the complete rectangle, the paired differences and their summary.

use std::collections::BTreeMap;

use super::rule::Rule;
use super::summary::{Summary, rectangle_of};
use super::units::Unit;

/// The tasks and seeds (each sorted) of a complete rectangle of the finite `cells`: every
/// pair of them has a cell. While some pair lacks one, the task or seed with the largest
/// share of missing cells is removed (ties: the one whose removal loses fewer present
/// cells, then a task before a seed, then the larger index), so a single missing cell
/// costs its task or its seed, whichever has fewer cells.
pub fn complete_rectangle(cells: &[(Unit, f64)]) -> (Vec<usize>, Vec<usize>) {
    let mut kept: BTreeMap<Unit, f64> = BTreeMap::new();
    for &(u, x) in cells {
        if x.is_finite() {
            kept.entry(u).or_insert(x);
        }
    }
    rectangle_of(&kept)
}

/// Paired differences `a − b` over the cells present (and finite) in both, in `a`'s order.
pub fn paired_differences(a: &[(Unit, f64)], b: &[(Unit, f64)]) -> Vec<(Unit, f64)> {
    a.iter()
        .filter_map(|(u, x)| {
            let y = b.iter().find(|(v, _)| v == u)?.1;
            (x.is_finite() && y.is_finite()).then_some((*u, x - y))
        })
        .collect()
}

/// The crossed interval of the paired differences `a − b`, under `rule`.
pub fn paired(a: &[(Unit, f64)], b: &[(Unit, f64)], rule: Rule) -> Summary {
    Summary::of_units(&paired_differences(a, b), rule)
}
