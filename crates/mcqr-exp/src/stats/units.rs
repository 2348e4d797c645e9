//! The cell of a measure, the interval level and Student's t quantile.

use std::collections::BTreeMap;

use statrs::distribution::{ContinuousCDF, StudentsT};

/// A cell of the crossed design: (test task index, seed index).
pub type Unit = (usize, usize);

/// The two-sided confidence level of every printed interval.
pub const LEVEL: f64 = 0.95;

/// The `p` quantile of Student's t with `df` > 0 degrees of freedom (NaN otherwise).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    if !(df > 0.0 && p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    let compute = || match StudentsT::new(0.0, 1.0, df) {
        Ok(t) => t.inverse_cdf(p),
        Err(_) => f64::NAN,
    };
    if df.fract() != 0.0 || df > 1e4 {
        return compute();
    }
    // Whole degrees of freedom (T − 1, S − 1) recur in every interval: remembered.
    thread_local! {
        static SEEN: std::cell::RefCell<BTreeMap<(u64, u64), f64>> =
            const { std::cell::RefCell::new(BTreeMap::new()) };
    }
    let key = (p.to_bits(), df.to_bits());
    if let Some(q) = SEEN.with(|m| m.borrow().get(&key).copied()) {
        return q;
    }
    let q = compute();
    SEEN.with(|m| {
        let mut m = m.borrow_mut();
        if m.len() < 4096 {
            m.insert(key, q);
        }
    });
    q
}
