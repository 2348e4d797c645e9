//! Checks of a learner's settings that every front end runs before a network is allocated.
//! A refusal names the setting by its field (`hidden`, `batch_size`); the CLI says it as its
//! flag and Python as its argument.

use std::fmt;

use cqr_learn::TaskData;
use cqr_learn::qnet::MAX_LAYERS;

/// Largest hidden layer width a network may have (a 10⁶-wide layer would need terabytes).
pub const MAX_WIDTH: usize = 65_536;

/// A refused setting: its field and why, the value included.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    /// The setting, as a config key (`hidden`, `batch_size`).
    pub field: &'static str,
    /// The value and what is allowed, e.g. `0: allowed 1..=3000 (…)`.
    pub reason: String,
}

impl fmt::Display for Refused {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` = {}", self.field, self.reason)
    }
}

impl std::error::Error for Refused {}

/// The hidden widths: 1 to 16 layers, each 1..=65536 wide.
pub fn check_hidden(hidden: &[usize]) -> Result<(), Refused> {
    let layers_ok = !hidden.is_empty() && hidden.len() <= MAX_LAYERS;
    if !layers_ok || hidden.iter().any(|&w| w == 0 || w > MAX_WIDTH) {
        return Err(Refused {
            field: "hidden",
            reason: format!(
                "{hidden:?}: give 1 to {MAX_LAYERS} widths, each in 1..={MAX_WIDTH} (paper: 256,256)"
            ),
        });
    }
    Ok(())
}

/// The minibatch against the rows of the smallest split it draws from: a batch larger than
/// the data is refused, not cut.
pub fn check_batch(batch: usize, tasks: &[TaskData]) -> Result<(), Refused> {
    let rows = tasks
        .iter()
        .map(|t| t.support.len().min(t.query.len()))
        .min()
        .unwrap_or(0);
    if batch == 0 || batch > rows {
        return Err(Refused {
            field: "batch_size",
            reason: format!(
                "{batch}: allowed 1..={rows} (the smallest support or query split of the tasks)"
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_and_layers_out_of_range_are_refused_naming_hidden() {
        assert!(check_hidden(&[256, 256]).is_ok());
        assert!(check_hidden(&[MAX_WIDTH]).is_ok());
        for bad in [
            vec![],
            vec![0],
            vec![MAX_WIDTH + 1],
            vec![8; MAX_LAYERS + 1],
        ] {
            let e = check_hidden(&bad).unwrap_err();
            assert_eq!(e.field, "hidden");
            assert!(e.reason.contains("1..=65536"), "{e}");
        }
    }

    #[test]
    fn a_batch_of_none_or_more_than_the_data_is_refused_naming_batch_size() {
        let e = check_batch(1, &[]).unwrap_err();
        assert_eq!(e.field, "batch_size");
        assert!(e.reason.contains("1..=0"), "{e}");
        assert!(check_batch(0, &[]).is_err());
    }
}
