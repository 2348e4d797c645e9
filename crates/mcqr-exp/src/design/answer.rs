//! The answer as text: the components, the calibration and the candidate table.

use std::fmt::Write as _;

use super::candidates::{Answer, Candidate, Request};
use super::claims::{DECIDES, DRAWS, deltas_of};
use crate::plan::estimate;

impl Answer {
    /// The candidate that decides the most claims within `budget_s` CPU seconds (ties: the
    /// one that answers the most paper's sizes, then the cheapest); None when none fits.
    pub fn best_within(&self, budget_s: f64) -> Option<&Candidate> {
        self.candidates
            .iter()
            .filter(|c| c.cpu_s <= budget_s)
            .min_by(|a, b| {
                b.score(self.delta_only)
                    .cmp(&a.score(self.delta_only))
                    .then(a.cpu_s.total_cmp(&b.cpu_s))
            })
    }

    /// The frontier: for each score ([`Candidate::score`]: claims decided, then paper's sizes
    /// answered) above (0, 0), the cheapest candidate reaching a better one than every cheaper
    /// candidate, cheapest first (the cheapest candidate alone when none scores).
    pub fn frontier(&self) -> Vec<&Candidate> {
        let mut out: Vec<&Candidate> = Vec::new();
        let mut best = (0, 0);
        for c in &self.candidates {
            let d = c.score(self.delta_only);
            if d > best {
                best = d;
                out.push(c);
            }
        }
        if out.is_empty() {
            out.extend(self.candidates.first());
        }
        out
    }
}

/// The Zen generation and matrix kernel a CPU-kind string names, to tell whether two
/// kinds are the same.
fn kind_tokens(kind: &str) -> (Option<String>, Option<String>) {
    let zen = kind
        .find("Zen ")
        .map(|i| kind[i..].chars().take(5).collect::<String>());
    let kernel = kind.find("kernel ").map(|i| {
        kind[i + 7..]
            .split([',', ')', ' '])
            .next()
            .unwrap_or("")
            .to_string()
    });
    (zen, kernel)
}

/// Whether the CPU kinds `a` and `b` (as [`estimate::this_cpu`] and a profile's machine
/// file name them) are the same generation on the same matrix kernel.
pub fn same_kind(a: &str, b: &str) -> bool {
    let (x, y) = (kind_tokens(a), kind_tokens(b));
    x.0.is_some() && x == y
}

fn hours(s: f64) -> String {
    format!("{:.2}", s / 3600.0)
}

fn pct(p: f64) -> String {
    format!("{:.2}", p)
}

impl Answer {
    /// The printed answer: the header, the components, the candidates (the frontier,
    /// within the budget if any, or every candidate with `all`) and, with a budget, the
    /// design that decides the most claims within it.
    pub fn text(&self, req: &Request, budget_h: Option<f64>, all: bool) -> String {
        let mut o = String::new();
        self.header(&mut o, req);
        self.components(&mut o, req);
        let budget_s = budget_h.map(|h| h * 3600.0);
        let shown: Vec<&Candidate> = if all {
            self.candidates
                .iter()
                .filter(|c| budget_s.is_none_or(|b| c.cpu_s <= b))
                .collect()
        } else {
            self.frontier()
                .into_iter()
                .filter(|c| budget_s.is_none_or(|b| c.cpu_s <= b))
                .collect()
        };
        let _ = writeln!(
            o,
            "\n## Candidates ({} of {}{})\n",
            if all {
                "every design"
            } else {
                "the cheapest design for each better score of decided claims and paper's sizes answered"
            },
            self.candidates.len(),
            budget_h.map_or(String::new(), |h| format!(", within {h} CPU-hours"))
        );
        if shown.is_empty() {
            let _ = writeln!(o, "No candidate fits.");
        } else {
            self.table(&mut o, req, &shown);
        }
        if let Some(h) = budget_h {
            self.within(&mut o, req, h);
        }
        o
    }

    /// The header: what the components come from, the plan, the base configuration and the
    /// cost model's calibration.
    fn header(&self, o: &mut String, req: &Request) {
        let cal = &req.calibration;
        let here = estimate::this_cpu();
        let _ = writeln!(o, "# mcqr-cli design\n");
        let _ = writeln!(
            o,
            "Components from the rows of {}. Analysis plan {}: interval rule `{}`, its half-width at the expected mean squares; power and equivalence from {} simulated intervals per design and claim (normal model). δ: {}. A claim is decided at power ≥ {DECIDES} at δ or probability of equivalence ≥ {DECIDES}{}.",
            req.from
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", then "),
            req.plan_cite,
            self.rule.name(),
            DRAWS,
            deltas_of(&req.plan)
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", "),
            if req.delta_only {
                " (δ alone: the run's own bound is not counted)"
            } else {
                ", or at power ≥ 0.8 at the run's own lower 95% bound where that lies beyond δ (an effect the run has shown to be at least that large; counting δ alone leaves this out)"
            }
        );
        let _ = writeln!(
            o,
            "\nA claim marked ✓ is decided; one marked ✓p has its paper's size answered: power ≥ {DECIDES} at the paper's size, so the interval tells the paper's effect from none either way (it excludes 0 with that chance if the paper's effect is true, and the paper's size with the same chance if there is none). Candidates rank by claims decided, then paper's sizes answered, then CPU time."
        );
        let b = &req.base;
        let _ = writeln!(
            o,
            "\nBase configuration `{}` ({}): {} train tasks {}, curves to {} epochs, read-out epoch {}, no Fig. 2 sweeps; each candidate sets its tasks, seeds, episodes, evaluated epochs and learners.",
            b.name,
            req.base_source,
            b.data.train_tasks,
            match b.meta.train_tasks {
                crate::config::TrainTaskDraw::PerSeed => "drawn per seed",
                _ => "shared by the seeds",
            },
            b.meta_test.curve_epochs,
            req.plan.readout_epoch
        );
        let _ = writeln!(
            o,
            "\nTime: the cost model calibrated on {} — CPU kind **{}**; {} core(s) for the wall time (the executor's rule: highest priority first).",
            cal.source.display(),
            cal.cpu_kind,
            req.cores
        );
        if same_kind(&here, &cal.cpu_kind) {
            let _ = writeln!(o, "This machine: {here} (the same kind).");
        } else {
            let _ = writeln!(
                o,
                "This machine: {here}. **No committed profiles of this kind: the times are those of the calibration's kind**, not this machine's."
            );
        }
        let _ = writeln!(o, "\n| part of the cost | factor on the model |\n|---|---|");
        for (p, f) in &cal.factors {
            let note = if cal.unmeasured.contains(p) {
                " (not measured: 1)"
            } else {
                ""
            };
            let _ = writeln!(o, "| {} | {f:.3}{note} |", p.name());
        }
        let _ = writeln!(
            o,
            "\n| profiled jobs | jobs | measured CPU s | model s | calibrated s | calibrated ÷ measured |\n|---|---|---|---|---|---|"
        );
        for c in &cal.checks {
            let _ = writeln!(
                o,
                "| {} | {} | {:.0} | {:.0} | {:.0} | {:.3} |",
                c.group,
                c.jobs,
                c.measured_s,
                c.model_s,
                c.predicted_s,
                c.ratio()
            );
        }
    }

    /// The variance components of each claim's paired differences.
    fn components(&self, o: &mut String, req: &Request) {
        let b = &req.base;
        let _ = writeln!(
            o,
            "\n## Variance components of the paired differences (SD, return ÷1000)\n\nσ_seed is used at its upper 95% bound, √max(((S−1)·MS_S/χ²_{{S−1, 0.025}} − MS_E)/T, 0), not its point estimate.\n\n| claim | comparison | run | T × S | e₀ | mean | σ_task | σ_seed (point) | σ_seed (upper 95%, used) | σ_res |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for (spec, p) in req.claims.iter().zip(&self.pilots) {
            match p {
                Some(p) => {
                    let _ = writeln!(
                        o,
                        "| {} | {} | {} | {} × {} | {} | {:+.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
                        spec.id,
                        spec.words(&req.plan),
                        p.run.display(),
                        p.tasks,
                        p.seeds,
                        p.episodes,
                        p.mean,
                        p.task.sqrt(),
                        p.seed_point.sqrt(),
                        p.seed_upper.sqrt(),
                        p.residual.sqrt()
                    );
                }
                None => {
                    let _ = writeln!(
                        o,
                        "| {} | {} | none of the runs has both learners at every epoch it reads | — | — | — | — | — | — | — |",
                        spec.id,
                        spec.words(&req.plan)
                    );
                }
            }
        }
        let _ = writeln!(
            o,
            "\nEpisodes: the rows hold each cell's mean over its episodes, so the episodes' noise cannot be separated from the residual. With fewer episodes than e₀, σ²_res is scaled by e₀/e (as if all of it were episode noise); with more, it is held at the run's (as if none were). The time to threshold is not sized here (its censored times need a rank test, not this normal model)."
        );
        if b.meta.train_tasks == crate::config::TrainTaskDraw::PerSeed {
            let _ = writeln!(
                o,
                "Train tasks per seed: the runs the components come from shared one draw of train tasks, so their seed component holds none of that draw's variance; the upper bound is the margin for it."
            );
        }
    }

    /// The candidates' table, one row per claim of each candidate.
    fn table(&self, o: &mut String, req: &Request, list: &[&Candidate]) {
        let _ = writeln!(
            o,
            "| T tasks | S seeds | episodes | learners | epochs evaluated | CPU h | wall h ({} cores) | decided | claim | expected ± (95%) | mean simulated ± | power at δ | power at paper's size | power at run's lower bound | P(equivalence \\| 0) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            req.cores
        );
        for c in list {
            let s = &c.shape;
            let lead = format!(
                "| {} | {} | {} | {} | {} ({}) | {} | {} | {}/{}{} ",
                s.tasks,
                s.seeds,
                s.episodes,
                s.learners.name(),
                epochs_text(&c.epochs),
                c.epochs.len(),
                hours(c.cpu_s),
                hours(c.wall_s),
                c.decided(self.delta_only),
                req.claims.len(),
                match c.paper_answers() {
                    0 => String::new(),
                    k => format!(", paper's size {k}"),
                }
            );
            let blank = "| | | | | | | | ";
            let mut first = true;
            for (spec, p) in req.claims.iter().zip(&c.claims) {
                let Some(p) = p else { continue };
                let head = if first { lead.as_str() } else { blank };
                first = false;
                let _ = writeln!(
                    o,
                    "{head}| {}{} | ±{:.4} | ±{:.4} | {} | {} | {} | {} |",
                    spec.id,
                    match (p.decides(self.delta_only), p.answers_paper()) {
                        (true, true) => " ✓ ✓p",
                        (true, false) => " ✓",
                        (false, true) => " ✓p",
                        (false, false) => "",
                    },
                    p.half,
                    p.mean_half,
                    pct(p.power_delta),
                    p.power_paper.map_or("—".into(), pct),
                    p.power_lower
                        .map_or("—".into(), |(l, w)| format!("{} (at {l:+.3})", pct(w))),
                    pct(p.equivalence)
                );
            }
            let not: Vec<&str> = req
                .claims
                .iter()
                .zip(&c.claims)
                .filter(|(_, p)| p.is_none())
                .map(|(spec, _)| spec.id)
                .collect();
            if !not.is_empty() {
                let head = if first { lead.as_str() } else { blank };
                let _ = writeln!(o, "{head}| not judged: {} | | | | | | |", not.join(", "));
            }
        }
    }

    /// The design that decides the most claims within `h` CPU-hours.
    fn within(&self, o: &mut String, req: &Request, h: f64) {
        let _ = writeln!(o, "\n## Within {h} CPU-hours\n");
        match self.best_within(h * 3600.0) {
            Some(c) => {
                let s = &c.shape;
                let decided: Vec<&str> = req
                    .claims
                    .iter()
                    .zip(&c.claims)
                    .filter(|(_, p)| p.is_some_and(|p| p.decides(self.delta_only)))
                    .map(|(spec, _)| spec.id)
                    .collect();
                let paper: Vec<&str> = req
                    .claims
                    .iter()
                    .zip(&c.claims)
                    .filter(|(_, p)| p.is_some_and(|p| p.answers_paper()))
                    .map(|(spec, _)| spec.id)
                    .collect();
                let _ = writeln!(
                    o,
                    "The design that decides the most claims: **{} tasks × {} seeds × {} episodes, learners `{}`, epochs {}**: {} CPU-hours, {} h wall on {} cores; decides {} of {}{}; answers the paper's size of {}{}.\n",
                    s.tasks,
                    s.seeds,
                    s.episodes,
                    s.learners.name(),
                    epochs_text(&c.epochs),
                    hours(c.cpu_s),
                    hours(c.wall_s),
                    req.cores,
                    decided.len(),
                    req.claims.len(),
                    if decided.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", decided.join(", "))
                    },
                    paper.len(),
                    if paper.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", paper.join(", "))
                    }
                );
                self.table(o, req, &[c]);
            }
            None => {
                let cheapest = self.candidates.first().map_or(f64::NAN, |c| c.cpu_s);
                let _ = writeln!(
                    o,
                    "No candidate fits: the cheapest needs {} CPU-hours.",
                    hours(cheapest)
                );
            }
        }
    }
}

/// The epochs as ranges: `0–5, 20`.
pub fn epochs_text(e: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < e.len() {
        let mut j = i;
        while j + 1 < e.len() && e[j + 1] == e[j] + 1 {
            j += 1;
        }
        // Every second epoch: 22, 24, …, 60.
        let mut k = i;
        while j == i
            && k + 1 < e.len()
            && e[k + 1] == e[k] + 2
            && (k + 2 >= e.len() || e[k + 2] != e[k + 1] + 1)
        {
            k += 1;
        }
        if j > i {
            out.push(format!("{}–{}", e[i], e[j]));
            i = j + 1;
        } else if k >= i + 2 {
            out.push(format!("{}–{} by 2", e[i], e[k]));
            i = k + 1;
        } else {
            out.push(e[i].to_string());
            i += 1;
        }
    }
    out.join(", ")
}
