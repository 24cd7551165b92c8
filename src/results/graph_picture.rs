//! The model's skill graph drawn as the paper's Fig. 1: the preconditions rho_0..rho_k (rho_k the
//! goal) in a row with the nominal skills between them, the failure modes below with their sizes,
//! the nominal skills' failures into them, and each recovery edge with its success q and the
//! REPS queries it got (a hand-engineered edge, dashed, with its name; in the SVG, a table under
//! the failure modes lists them, since the curves of one mode would cover each other's labels);
//! the recovery value iteration chooses per failure mode is drawn bold. As SVG, and as DOT for
//! Graphviz users.

use crate::method::graph::{Edge, Values};
use crate::method::train::TrainingState;

/// A failure into a mode less likely than this is not drawn (it would only clutter).
const SHOWN_FAILURE: f64 = 0.05;

/// What the picture says of each part, from the model.
struct Parts<'a> {
    state: &'a TrainingState,
    values: &'a Values,
}

impl Parts<'_> {
    /// The nominal skill that starts at rho_i (the preconditions are named by their skills).
    fn skill(&self, i: usize) -> &str {
        self.state
            .chain
            .preconditions
            .get(i)
            .map_or("", |p| p.name.as_str())
    }

    /// Every recovery edge out of every failure mode.
    fn recoveries(&self) -> Vec<Drawn> {
        let g = &self.state.graph;
        let mut out = vec![];
        for m in 0..g.failure_modes() {
            for (edge, target, q) in g.edges(m) {
                let label = match edge {
                    Edge::Learned(j) => {
                        let n = self
                            .state
                            .log
                            .iter()
                            .filter(|r| (r.failure_mode, r.target) == (m, j))
                            .count();
                        format!("q {q:.2}, {}", queries(n))
                    }
                    Edge::Heuristic(h) => format!("{} q {q:.2}", h.name()),
                };
                out.push(Drawn {
                    mode: m,
                    target,
                    label,
                    hand: matches!(edge, Edge::Heuristic(_)),
                    chosen: self.values.best_recovery.get(m) == Some(&Some(edge)),
                });
            }
        }
        out
    }

    /// The nominal skills' failures into modes: (skill, mode, probability), the likely ones.
    fn failures(&self) -> Vec<(usize, usize, f64)> {
        let g = &self.state.graph;
        let mut out = vec![];
        for (i, row) in g.failure_given_nominal.iter().enumerate() {
            for (m, p) in row.iter().enumerate() {
                if *p >= SHOWN_FAILURE && g.nominal_success[i] < 1.0 {
                    out.push((i, m, *p));
                }
            }
        }
        out
    }
}

/// A recovery edge as drawn.
struct Drawn {
    mode: usize,
    target: usize,
    /// Its q, and the REPS queries it got or the hand-engineered recovery's name.
    label: String,
    /// Hand-engineered.
    hand: bool,
    chosen: bool,
}

/// "1 query", "n queries".
fn queries(n: usize) -> String {
    match n {
        1 => "1 query".into(),
        n => format!("{n} queries"),
    }
}

/// The graph in Graphviz's DOT.
pub fn dot(state: &TrainingState, values: &Values) -> String {
    let p = Parts { state, values };
    let g = &state.graph;
    let mut s = String::from(
        "digraph skill_graph {\n  rankdir=LR;\n  node [fontname=\"sans-serif\"];\n  edge [fontname=\"sans-serif\", fontsize=10];\n",
    );
    s.push_str("  { rank=same;");
    for j in 0..=g.preconditions() {
        s.push_str(&format!(" rho{j};"));
    }
    s.push_str(" }\n");
    for j in 0..=g.preconditions() {
        s.push_str(&format!(
            "  rho{j} [shape=circle, label=\"rho{j}: {}\"];\n",
            p.skill(j)
        ));
    }
    for (m, size) in g.failure_sizes.iter().enumerate() {
        s.push_str(&format!(
            "  f{m} [shape=box, style=filled, fillcolor=\"#fde0dd\", label=\"f{m} ({size} failures)\"];\n"
        ));
    }
    for (i, q) in g.nominal_success.iter().enumerate() {
        s.push_str(&format!(
            "  rho{i} -> rho{} [label=\"{} q {q:.2}\", penwidth=2];\n",
            i + 1,
            p.skill(i)
        ));
    }
    for (i, m, pr) in p.failures() {
        s.push_str(&format!(
            "  rho{i} -> f{m} [style=dashed, color=gray, label=\"{pr:.2}\"];\n"
        ));
    }
    for r in p.recoveries() {
        let colour = if r.chosen {
            "color=\"#1f77b4\", penwidth=3"
        } else {
            "color=gray"
        };
        let dash = if r.hand { ", style=dashed" } else { "" };
        s.push_str(&format!(
            "  f{} -> rho{} [{colour}{dash}, label=\"{}\"];\n",
            r.mode, r.target, r.label
        ));
    }
    s.push_str("}\n");
    s
}

const ROW_Y: f64 = 90.0;
const MODE_Y: f64 = 330.0;
const STEP: f64 = 230.0;
const LEFT: f64 = 110.0;
const RADIUS: f64 = 30.0;
/// Baseline of the first row of the table of recoveries, below the failure modes, the rows'
/// spacing, and the width of a column (the longest entry, "rho0 recover-to-start q 1.00").
const TABLE_Y: f64 = MODE_Y + 60.0;
const TABLE_LINE: f64 = 14.0;
const TABLE_COLUMN: f64 = 190.0;

/// The graph as an SVG picture: preconditions in a row at the top, failure modes below.
pub fn svg(state: &TrainingState, values: &Values) -> String {
    let p = Parts { state, values };
    let g = &state.graph;
    let n = g.preconditions() + 1;
    let modes = g.failure_modes();
    let width = LEFT * 2.0 + STEP * (n.max(1) - 1) as f64;
    let rho_x = |j: usize| LEFT + STEP * j as f64;
    let mode_x = |m: usize| {
        if modes <= 1 {
            width / 2.0
        } else {
            LEFT + (width - 2.0 * LEFT) * m as f64 / (modes - 1) as f64
        }
    };
    let name = |j: usize| {
        if j + 1 == n {
            "goal".to_string()
        } else {
            format!("rho{j}")
        }
    };
    let recoveries = p.recoveries();
    // The table's columns after each mode's name, and the lines each mode's recoveries take.
    let table_x = LEFT / 2.0 + 28.0;
    let columns = (((width - LEFT / 2.0 - table_x) / TABLE_COLUMN).floor() as usize).max(1);
    let lines: Vec<usize> = (0..modes)
        .map(|m| {
            let k = recoveries.iter().filter(|r| r.mode == m).count();
            k.div_ceil(columns).max(1)
        })
        .collect();
    let height =
        (TABLE_Y + TABLE_LINE * (lines.iter().sum::<usize>().max(1) - 1) as f64 + 16.0).round();
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"11\">\n\
         <defs><marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"10\" refY=\"5\" markerUnits=\"userSpaceOnUse\" markerWidth=\"10\" markerHeight=\"10\" orient=\"auto\"><path d=\"M0,0 L10,5 L0,10 z\"/></marker></defs>\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">skill graph: VoF {:.2} after {} REPS queries; bold: the recovery value iteration chooses; dashed: hand-engineered</text>\n",
        width / 2.0,
        g.value_of_failures().unwrap_or(f64::NAN),
        state.log.len()
    );
    // Failures and recoveries first, so the nodes are drawn over their ends.
    for (i, m, pr) in p.failures() {
        let (x0, x1) = ((rho_x(i) + rho_x(i + 1)) / 2.0, mode_x(m));
        s.push_str(&format!(
            "<line class=\"failure\" x1=\"{x0:.1}\" y1=\"{:.1}\" x2=\"{x1:.1}\" y2=\"{:.1}\" stroke=\"#bbb\" stroke-dasharray=\"4 3\" stroke-width=\"{:.2}\"/>\n",
            ROW_Y + 8.0,
            MODE_Y - 18.0,
            0.5 + 2.0 * pr
        ));
    }
    for r in &recoveries {
        let (m, j, said) = (r.mode, r.target, &r.label);
        let (x0, y0, x1, y1) = (mode_x(m), MODE_Y - 18.0, rho_x(j), ROW_Y + RADIUS);
        // Bend each edge sideways by its target (a hand-engineered one the other way), so the
        // edges of one mode fan out.
        let side = if r.hand { -1.0 } else { 1.0 };
        let (cx, cy) = (
            (x0 + x1) / 2.0 + side * 25.0 * (j as f64 - n as f64 / 2.0 + 0.5),
            (y0 + y1) / 2.0,
        );
        let (colour, w) = if r.chosen {
            ("#1f77b4", 3.0)
        } else {
            ("#999", 1.0)
        };
        let dash = if r.hand {
            " stroke-dasharray=\"6 3\""
        } else {
            ""
        };
        let what = if r.hand {
            format!("from f{m} to rho{j}")
        } else {
            format!("recovery ({m}, {j})")
        };
        s.push_str(&format!(
            "<path class=\"recovery\" d=\"M{x0:.1},{y0:.1} Q{cx:.1},{cy:.1} {x1:.1},{y1:.1}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"{w}\"{dash} marker-end=\"url(#arrow)\"><title>{what}: {said}</title></path>\n"
        ));
        if r.chosen {
            // On the curve near its failure mode, where the labels of two modes do not meet; a
            // white halo keeps it readable over the edges it crosses.
            let at = |p0: f64, c: f64, p1: f64| 0.49 * p0 + 0.42 * c + 0.09 * p1;
            let (lx, ly) = (at(x0, cx, x1), at(y0, cy, y1));
            s.push_str(&format!(
                "<text x=\"{lx:.1}\" y=\"{ly:.1}\" fill=\"{colour}\" stroke=\"white\" stroke-width=\"4\" paint-order=\"stroke\" text-anchor=\"middle\">{said}</text>\n"
            ));
        }
    }
    for (i, q) in g.nominal_success.iter().enumerate() {
        let (x0, x1) = (rho_x(i) + RADIUS, rho_x(i + 1) - RADIUS);
        s.push_str(&format!(
            "<line class=\"nominal\" x1=\"{x0:.1}\" y1=\"{ROW_Y}\" x2=\"{x1:.1}\" y2=\"{ROW_Y}\" stroke=\"black\" stroke-width=\"2\" marker-end=\"url(#arrow)\"/>\n\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\n\
             <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">q {q:.2}</text>\n",
            ROW_Y - 20.0,
            p.skill(i),
            ROW_Y - 7.0,
            x = (x0 + x1) / 2.0,
        ));
    }
    for j in 0..n {
        let label = name(j);
        s.push_str(&format!(
            "<circle class=\"precondition\" cx=\"{:.1}\" cy=\"{ROW_Y}\" r=\"{RADIUS}\" fill=\"#e5f0fa\" stroke=\"black\"/>\n\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{label}</text>\n\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#555\">V {:.2}</text>\n",
            rho_x(j),
            rho_x(j),
            ROW_Y - 2.0,
            rho_x(j),
            ROW_Y + 12.0,
            values.precondition.get(j).copied().unwrap_or(f64::NAN)
        ));
    }
    for (m, size) in g.failure_sizes.iter().enumerate() {
        s.push_str(&format!(
            "<rect class=\"failure-mode\" x=\"{:.1}\" y=\"{:.1}\" width=\"80\" height=\"36\" rx=\"4\" fill=\"#fde0dd\" stroke=\"black\"/>\n\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">f{m}: {size} failures</text>\n\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\" fill=\"#555\">V {:.2}</text>\n",
            mode_x(m) - 40.0,
            MODE_Y - 18.0,
            mode_x(m),
            MODE_Y - 2.0,
            mode_x(m),
            MODE_Y + 12.0,
            values.failure_mode.get(m).copied().unwrap_or(f64::NAN)
        ));
    }
    // The curves name only the chosen recoveries: here is every one, with its q and queries.
    s.push_str(&format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" fill=\"#555\">recoveries by failure mode, to where, with their q and REPS queries (a hand-engineered one with its name); bold: chosen</text>\n",
        LEFT / 2.0,
        TABLE_Y - TABLE_LINE - 2.0
    ));
    let mut y = TABLE_Y;
    for (m, lines) in lines.iter().enumerate() {
        s.push_str(&format!(
            "<text class=\"recovery-table\" x=\"{:.1}\" y=\"{y:.1}\" font-size=\"10\">f{m}:</text>\n",
            LEFT / 2.0
        ));
        for (k, r) in recoveries.iter().filter(|r| r.mode == m).enumerate() {
            let style = if r.chosen {
                " font-weight=\"bold\" fill=\"#1f77b4\""
            } else {
                ""
            };
            s.push_str(&format!(
                "<text class=\"recovery-entry\" x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\"{style}>{} {}</text>\n",
                table_x + TABLE_COLUMN * (k % columns) as f64,
                y + TABLE_LINE * (k / columns) as f64,
                name(r.target),
                r.label
            ));
        }
        y += TABLE_LINE * *lines as f64;
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::model::Model;

    fn shipped() -> (TrainingState, Values) {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bags/model.json");
        let state = Model::load(&file).unwrap().state;
        let values = state.graph.value_iteration().unwrap();
        (state, values)
    }

    #[test]
    fn every_precondition_mode_and_recovery_is_drawn_and_the_chosen_ones_bold() {
        let (state, values) = shipped();
        let skills = state.graph.nominal_success.len();
        let g = &state.graph;
        let edges: usize = (0..g.failure_modes()).map(|m| g.edges(m).count()).sum();
        let chosen = values.best_recovery.iter().flatten().count();
        assert!(edges > 0 && chosen > 0);
        let svg = svg(&state, &values);
        assert!(
            svg.contains(">RotateHandle</text>"),
            "the nominal skills are named"
        );
        assert_eq!(
            svg.matches(">q 0.").count() + svg.matches(">q 1.").count(),
            skills
        );
        assert_eq!(
            svg.matches("class=\"precondition\"").count(),
            g.preconditions() + 1
        );
        assert_eq!(
            svg.matches("class=\"failure-mode\"").count(),
            g.failure_modes()
        );
        assert_eq!(svg.matches("class=\"recovery\"").count(), edges);
        assert_eq!(svg.matches("stroke-width=\"3\"").count(), chosen);
        // The table names every recovery, the chosen ones bold, and their queries add up to the
        // training log.
        assert_eq!(
            svg.matches("class=\"recovery-table\"").count(),
            g.failure_modes()
        );
        let entries: Vec<&str> = svg
            .lines()
            .filter(|l| l.contains("class=\"recovery-entry\""))
            .collect();
        assert_eq!(entries.len(), edges);
        assert_eq!(
            entries
                .iter()
                .filter(|l| l.contains("font-weight=\"bold\""))
                .count(),
            chosen
        );
        let table_queries: usize = entries
            .iter()
            .filter_map(|l| l.strip_suffix("</text>"))
            .filter_map(|t| t.rsplit_once(", "))
            .filter_map(|(_, t)| t.split_once(' '))
            .filter_map(|(k, word)| ["query", "queries"].contains(&word).then_some(k))
            .filter_map(|k| k.parse::<usize>().ok())
            .sum();
        assert_eq!(table_queries, state.log.len());
        assert_eq!(svg.matches("class=\"nominal\"").count(), skills);
        // Well formed as far as the elements go: every opened element is closed.
        assert_eq!(svg.matches("</path>").count(), edges);
        for tag in ["svg", "title", "text", "defs", "marker"] {
            let opened =
                svg.matches(&format!("<{tag} ")).count() + svg.matches(&format!("<{tag}>")).count();
            let closed = svg.matches(&format!("</{tag}>")).count();
            assert_eq!(opened, closed, "<{tag}>");
        }
        // The queries each recovery got add up to the training log.
        let dot = dot(&state, &values);
        let queries: usize = dot
            .lines()
            .filter_map(|l| l.rsplit_once(", "))
            .filter_map(|(_, t)| t.strip_suffix("\"];"))
            .filter_map(|t| t.split_once(' '))
            .filter_map(|(n, word)| ["query", "queries"].contains(&word).then_some(n))
            .filter_map(|n| n.parse::<usize>().ok())
            .sum();
        assert_eq!(queries, state.log.len());
        assert_eq!(dot.matches(" -> rho").count(), edges + skills);
        assert_eq!(dot.matches("penwidth=3").count(), chosen);
    }
}
