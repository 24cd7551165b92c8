//! Results as people read them: the evaluation tables in Markdown (per strategy, learned against
//! each other strategy paired by episode, and where recovery happens), and SVG plots of the value
//! of failures against REPS queries per allocator (mean and min-max band over seeds) and of how
//! each allocator spent its queries across recoveries (i, j).

use crate::method::train::TrainingState;
use crate::results::eval::{Evaluation, Paired, Recovered};
use crate::results::policy::Strategy;
use crate::results::stats::PairedDifference;
use crate::robot::episode::FailureKind;
use std::collections::BTreeMap;
use std::fmt::Write;

/// One training run as the report sees it.
pub struct Run {
    /// The model file's name, without its extension.
    pub name: String,
    /// The allocator, `+ heuristic edges` when it planned over the hand-engineered edges too (a
    /// run of its own in the plots).
    pub allocator: String,
    pub seed: u64,
    /// VoF before any query, then after each.
    pub vof: Vec<f64>,
    /// Queries spent on each recovery (failure mode, target).
    pub allocation: BTreeMap<(usize, usize), usize>,
}

impl Run {
    pub fn of(name: &str, state: &TrainingState) -> Self {
        let mut vof = vec![state.initial_vof];
        let mut allocation = BTreeMap::new();
        for r in &state.log {
            vof.push(r.vof);
            *allocation.entry((r.failure_mode, r.target)).or_insert(0) += 1;
        }
        let allocator = serde_json::to_value(state.config.allocation.allocator)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        let allocator = if state.config.graph.heuristic_edges {
            format!("{allocator} + heuristic edges")
        } else {
            allocator
        };
        Run {
            name: name.to_string(),
            allocator,
            seed: state.config.seed,
            vof,
            allocation,
        }
    }
}

/// What `reskill evaluate` prints: the results, learned against the others paired by episode,
/// and where each strategy recovers.
pub fn evaluation_text(e: &Evaluation) -> String {
    format!(
        "evaluation on {}: {} seeds x {} episodes\n{}\n{}\n{}",
        e.handle,
        e.seeds,
        e.episodes,
        results_table(e),
        paired_table(e),
        recovery_tables(e)
    )
}

/// The evaluation table (rates in %, costs in m; mean +- sd over seeds).
pub fn results_table(eval: &Evaluation) -> String {
    let mut s = String::from("| strategy | success % | cost (m) |\n|---|---|---|\n");
    for name in Strategy::ALL.map(Strategy::name) {
        let Some(r) = eval.strategies.get(name) else {
            continue;
        };
        let _ = writeln!(
            s,
            "| {name} | {:.1} +- {:.1} | {:.2} +- {:.2} |",
            100.0 * r.success_rate,
            100.0 * r.success_sd,
            r.cost_m,
            r.cost_sd
        );
    }
    s
}

/// A paired difference as `mean [lo, hi]`, scaled by `scale`, with `digits` decimals.
fn difference(d: &PairedDifference, scale: f64, digits: usize) -> String {
    let v = |x: f64| format!("{:+.digits$}", scale * x);
    match d.ci95 {
        Some([lo, hi]) => format!("{} [{}, {}]", v(d.mean), v(lo), v(hi)),
        None => format!("{} (no interval)", v(d.mean)),
    }
}

/// Learned, and learned+heuristics, minus each other strategy, paired by episode, with the 95 %
/// intervals; "beats" only where the success interval excludes zero.
pub fn paired_table(eval: &Evaluation) -> String {
    [
        (Strategy::Learned, &eval.paired),
        (
            Strategy::LearnedWithHeuristics,
            &eval.paired_with_heuristics,
        ),
    ]
    .into_iter()
    .filter(|(_, table)| !table.is_empty())
    .map(|(base, table)| paired_rows(base.name(), table))
    .collect::<Vec<_>>()
    .join("\n")
}

/// `base` minus each strategy in `table`.
fn paired_rows(base: &str, table: &BTreeMap<String, Paired>) -> String {
    let n = table.values().map(|p| p.success.n).max().unwrap_or(0);
    let mut s = format!(
        "{base} minus each strategy, paired over the same {n} episodes (95 % t interval):\n\n\
         | strategy | success (points) | cost (m) | {base} beats it |\n|---|---|---|---|\n"
    );
    for name in Strategy::ALL.map(Strategy::name) {
        let Some(p) = table.get(name) else {
            continue;
        };
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} |",
            difference(&p.success, 100.0, 2),
            difference(&p.cost_m, 1.0, 3),
            if p.beats { "yes" } else { "no" }
        );
    }
    s
}

/// Rows (failure modes or kinds), a column per strategy that checks preconditions; each cell the
/// share of the episodes whose first failure was in the row that still opened the door, and
/// how many of how many.
fn recovery_table(
    title: &str,
    rows: &[String],
    cells: &BTreeMap<String, BTreeMap<String, Recovered>>,
) -> String {
    let columns: Vec<&str> = Strategy::ALL
        .map(Strategy::name)
        .into_iter()
        .filter(|n| cells.contains_key(*n))
        .collect();
    let mut s = format!("| {title} | {} |\n|---|", columns.join(" | "));
    s.push_str(&"---|".repeat(columns.len()));
    s.push('\n');
    for row in rows {
        let _ = write!(s, "| {row} |");
        for c in &columns {
            let r = cells[*c].get(row).copied().unwrap_or_default();
            if r.episodes == 0 {
                s.push_str(" - (0) |");
            } else {
                let pct = 100.0 * r.door_open as f64 / r.episodes as f64;
                let _ = write!(s, " {pct:.0} % ({}/{}) |", r.door_open, r.episodes);
            }
        }
        s.push('\n');
    }
    s
}

/// Where recovery happens: per failure mode and per failure kind of the first failure, how often
/// each strategy still opened the door (open-loop checks no precondition and sees no failure).
pub fn recovery_tables(eval: &Evaluation) -> String {
    if eval.by_failure_mode.is_empty() {
        return String::new();
    }
    let by_mode: BTreeMap<String, BTreeMap<String, Recovered>> = eval
        .by_failure_mode
        .iter()
        .map(|(k, v)| {
            let cells = v.iter().map(|(m, r)| (m.to_string(), *r)).collect();
            (k.clone(), cells)
        })
        .collect();
    let mut modes: Vec<usize> = eval
        .by_failure_mode
        .values()
        .flat_map(|v| v.keys().copied())
        .collect();
    modes.sort_unstable();
    modes.dedup();
    let modes: Vec<String> = modes.iter().map(usize::to_string).collect();
    let kinds: Vec<String> = FailureKind::ALL
        .iter()
        .map(|k| k.name().to_string())
        .filter(|k| eval.by_failure_kind.values().any(|v| v.contains_key(k)))
        .collect();
    format!(
        "door opened after a first failure, by its failure mode and kind (episodes opened / \
         episodes with that first failure):\n\n{}\n{}",
        recovery_table("failure mode", &modes, &by_mode),
        recovery_table("failure kind", &kinds, &eval.by_failure_kind)
    )
}

/// Per training run: its final VoF and the queries it spent to first reach it (a run that
/// plans over the hand-engineered edges may need far fewer than its budget).
pub fn runs_table(runs: &[Run]) -> String {
    let mut s = String::from(
        "| model | allocator | seed | queries | initial VoF | final VoF | queries to reach the final VoF |\n|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let last = r.vof.last().copied().unwrap_or(f64::NAN);
        let reached = r.vof.iter().position(|&v| v >= last - 1e-9).unwrap_or(0);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.3} | {last:.3} | {reached} |",
            r.name,
            r.allocator,
            r.seed,
            r.vof.len() - 1,
            r.vof.first().copied().unwrap_or(f64::NAN),
        );
    }
    s
}

/// Per seed: MetaReSkill's final VoF against round-robin's, and the share of the budget
/// MetaReSkill needed to reach round-robin's best VoF.
pub fn comparison_table(runs: &[Run]) -> String {
    let mut s = String::from(
        "| seed | MetaReSkill final VoF | round-robin final VoF | budget share to reach round-robin's best |\n|---|---|---|---|\n",
    );
    let find = |a: &str, seed| runs.iter().find(|r| r.allocator == a && r.seed == seed);
    let mut seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    for seed in seeds {
        let (Some(m), Some(rr)) = (find("metareskill", seed), find("round-robin", seed)) else {
            continue;
        };
        let best = rr.vof.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let budget = (m.vof.len() - 1).max(1);
        let reached = m.vof.iter().position(|&v| v >= best - 1e-12);
        let share = reached.map_or("not reached".to_string(), |q| {
            format!("{:.0} %", 100.0 * q as f64 / budget as f64)
        });
        let _ = writeln!(
            s,
            "| {seed} | {:.3} | {:.3} | {share} |",
            m.vof.last().copied().unwrap_or(f64::NAN),
            rr.vof.last().copied().unwrap_or(f64::NAN)
        );
    }
    s
}

const W: f64 = 640.0;
const H: f64 = 400.0;
const PAD: f64 = 60.0;
const COLOURS: [&str; 4] = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];

fn svg_frame(title: &str, x_label: &str, y_label: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"12\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"20\" text-anchor=\"middle\" font-size=\"14\">{title}</text>\n\
         <text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{x_label}</text>\n\
         <text x=\"15\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 15 {})\">{y_label}</text>\n\
         <rect x=\"{PAD}\" y=\"{PAD}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>\n",
        W / 2.0,
        W / 2.0,
        H - 15.0,
        H / 2.0,
        H / 2.0,
        W - 2.0 * PAD,
        H - 2.0 * PAD
    )
}

/// The VoF axis. Training takes the VoF from about -c_fail to a few step costs, so when every
/// VoF is negative the axis is logarithmic in the cost -VoF (a linear one would flatten all but
/// the first queries); otherwise linear. Values are mapped to an increasing coordinate.
struct VofAxis {
    log: bool,
    lo: f64,
    hi: f64,
}

impl VofAxis {
    fn of(values: impl Iterator<Item = f64> + Clone) -> Self {
        let log = values.clone().next().is_some() && values.clone().all(|v| v < 0.0);
        let mut axis = VofAxis {
            log,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        };
        for v in values {
            let t = axis.t(v);
            (axis.lo, axis.hi) = (axis.lo.min(t), axis.hi.max(t));
        }
        if axis.lo > axis.hi {
            (axis.lo, axis.hi) = (-1.0, 1.0);
        } else if axis.lo == axis.hi {
            (axis.lo, axis.hi) = (axis.lo - 1.0, axis.lo + 1.0);
        }
        axis
    }

    fn t(&self, v: f64) -> f64 {
        if self.log { -(-v).log10() } else { v }
    }

    /// Where `v` falls between the bottom (0) and the top (1) of the plot.
    fn frac(&self, v: f64) -> f64 {
        (self.t(v) - self.lo) / (self.hi - self.lo)
    }

    /// Labelled values: the ends of the range and, on a log axis, the powers of ten between.
    fn ticks(&self) -> Vec<f64> {
        let end = |t: f64| if self.log { -(10f64.powf(-t)) } else { t };
        let mut ticks = vec![end(self.lo), end(self.hi)];
        if self.log {
            let min_gap = 14.0 / (H - 2.0 * PAD);
            for p in (-self.hi).ceil() as i32..=(-self.lo).floor() as i32 {
                let v = -(10f64.powi(p));
                if ticks
                    .iter()
                    .all(|&e| (self.frac(v) - self.frac(e)).abs() > min_gap)
                {
                    ticks.push(v);
                }
            }
        }
        ticks
    }
}

/// VoF against REPS queries: per allocator, the mean over seeds and the min-max band.
pub fn vof_plot(runs: &[Run]) -> String {
    let mut groups: BTreeMap<&str, Vec<&Run>> = BTreeMap::new();
    for r in runs {
        groups.entry(&r.allocator).or_default().push(r);
    }
    let len = runs.iter().map(|r| r.vof.len()).max().unwrap_or(1).max(2);
    let axis = VofAxis::of(runs.iter().flat_map(|r| r.vof.iter().copied()));
    let x = |q: usize| PAD + (W - 2.0 * PAD) * q as f64 / (len - 1) as f64;
    let y = |v: f64| H - PAD - (H - 2.0 * PAD) * axis.frac(v);
    let y_label = if axis.log { "VoF (log scale)" } else { "VoF" };
    let mut s = svg_frame("Value of failures during training", "REPS queries", y_label);
    for t in [0, len - 1] {
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{t}</text>",
            x(t),
            H - PAD + 15.0
        );
    }
    for v in axis.ticks() {
        let _ = writeln!(
            s,
            "<line x1=\"{PAD}\" y1=\"{0:.1}\" x2=\"{1}\" y2=\"{0:.1}\" stroke=\"#ddd\"/>\n\
             <text x=\"{2:.1}\" y=\"{3:.1}\" text-anchor=\"end\">{v:.2}</text>",
            y(v),
            W - PAD,
            PAD - 5.0,
            y(v) + 4.0
        );
    }
    for (g, (name, rs)) in groups.iter().enumerate() {
        let colour = COLOURS[g % COLOURS.len()];
        // Allocators agree during MetaReSkill's round-robin warm-up: dashes keep both visible.
        let dash = if g > 0 {
            " stroke-dasharray=\"6 4\""
        } else {
            ""
        };
        let at =
            |q: usize| -> Vec<f64> { rs.iter().filter_map(|r| r.vof.get(q).copied()).collect() };
        let n = rs.iter().map(|r| r.vof.len()).min().unwrap_or(0);
        let mut band_hi = String::new();
        let mut band_lo = Vec::new();
        let mut mean = String::new();
        for q in 0..n {
            let v = at(q);
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let (a, b) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            let _ = write!(band_hi, "{:.1},{:.1} ", x(q), y(b));
            band_lo.push(format!("{:.1},{:.1}", x(q), y(a)));
            let _ = write!(mean, "{:.1},{:.1} ", x(q), y(m));
        }
        band_lo.reverse();
        let _ = writeln!(
            s,
            "<polygon points=\"{band_hi}{}\" fill=\"{colour}\" fill-opacity=\"0.2\"/>",
            band_lo.join(" ")
        );
        let _ = writeln!(
            s,
            "<polyline points=\"{mean}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"{dash}/>"
        );
        // The legend sits bottom right, below curves that rise early and stay high.
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" fill=\"{colour}\">{name} ({} seeds)</text>",
            W - PAD - 10.0,
            H - PAD - 10.0 - 18.0 * (groups.len() - 1 - g) as f64,
            rs.len()
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Queries per recovery (i, j), summed over seeds, one bar per allocator.
pub fn allocation_plot(runs: &[Run]) -> String {
    let mut totals: BTreeMap<&str, BTreeMap<(usize, usize), usize>> = BTreeMap::new();
    for r in runs {
        let t = totals.entry(&r.allocator).or_default();
        for (&k, &n) in &r.allocation {
            *t.entry(k).or_insert(0) += n;
        }
    }
    let mut keys: Vec<(usize, usize)> = totals.values().flat_map(|t| t.keys().copied()).collect();
    keys.sort_unstable();
    keys.dedup();
    let max = totals
        .values()
        .flat_map(|t| t.values().copied())
        .max()
        .unwrap_or(1)
        .max(1);
    let groups = totals.len().max(1);
    let slot = (W - 2.0 * PAD) / keys.len().max(1) as f64;
    let bar = slot * 0.8 / groups as f64;
    let mut s = svg_frame(
        "REPS queries per recovery (failure mode i, target j), summed over seeds",
        "recovery (i, j)",
        "queries",
    );
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{max}</text>",
        PAD - 5.0,
        PAD + 4.0
    );
    for (k, key) in keys.iter().enumerate() {
        let x0 = PAD + slot * k as f64 + slot * 0.1;
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-size=\"9\">{},{}</text>",
            x0 + slot * 0.4,
            H - PAD + 14.0,
            key.0,
            key.1
        );
        for (g, t) in totals.values().enumerate() {
            let n = t.get(key).copied().unwrap_or(0);
            let h = (H - 2.0 * PAD) * n as f64 / max as f64;
            let _ = writeln!(
                s,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{bar:.1}\" height=\"{h:.1}\" fill=\"{}\"/>",
                x0 + bar * g as f64,
                H - PAD - h,
                COLOURS[g % COLOURS.len()]
            );
        }
    }
    for (g, name) in totals.keys().enumerate() {
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" fill=\"{}\">{name}</text>",
            W - PAD - 120.0,
            PAD + 18.0 * (g + 1) as f64,
            COLOURS[g % COLOURS.len()]
        );
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(allocator: &str, vof: Vec<f64>) -> Run {
        Run {
            name: format!("{allocator}-1"),
            allocator: allocator.into(),
            seed: 1,
            vof,
            allocation: BTreeMap::new(),
        }
    }

    #[test]
    fn a_run_reaches_its_final_vof_at_the_first_query_that_gives_it() {
        let table = runs_table(&[run("metareskill", vec![-100.0, -5.0, -3.0, -4.0, -3.0])]);
        let row = table.lines().nth(2).expect("one row");
        assert_eq!(
            row,
            "| metareskill-1 | metareskill | 1 | 4 | -100.000 | -3.000 | 2 |"
        );
    }

    #[test]
    fn negative_vof_is_plotted_on_a_log_axis_of_the_cost() {
        let axis = VofAxis::of([-100.0, -10.0, -1.0].into_iter());
        assert!(axis.log);
        assert!((axis.frac(-100.0)).abs() < 1e-12);
        assert!((axis.frac(-10.0) - 0.5).abs() < 1e-12);
        assert!((axis.frac(-1.0) - 1.0).abs() < 1e-12);
        let svg = vof_plot(&[run("metareskill", vec![-100.0, -10.0, -1.0])]);
        assert!(svg.contains("VoF (log scale)"));
        for label in [">-100.00<", ">-10.00<", ">-1.00<"] {
            assert!(svg.contains(label), "missing tick {label}");
        }
        // The mean passes the middle of the plot at -10.
        let mid = H / 2.0;
        assert!(svg.contains(&format!(",{mid:.1} ")), "{svg}");
    }

    #[test]
    fn a_vof_of_zero_or_above_gets_a_linear_axis() {
        let axis = VofAxis::of([-4.0, 0.0, 4.0].into_iter());
        assert!(!axis.log);
        assert!((axis.frac(0.0) - 0.5).abs() < 1e-12);
        let svg = vof_plot(&[run("round-robin", vec![-4.0, 0.0, 4.0])]);
        assert!(svg.contains(">VoF<") && !svg.contains("log scale"));
    }
}
