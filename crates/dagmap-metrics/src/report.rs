use crate::counts::Counts;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Precision, recall and F1; `None` where the denominator is zero.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// Precision.
    pub precision: Option<f64>,
    /// Recall.
    pub recall: Option<f64>,
    /// F1, the harmonic mean.
    pub f1: Option<f64>,
}

impl Rates {
    /// From precision and recall.
    pub fn new(precision: Option<f64>, recall: Option<f64>) -> Self {
        let f1 = match (precision, recall) {
            (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
            (Some(_), Some(_)) => Some(0.0),
            _ => None,
        };
        Self {
            precision,
            recall,
            f1,
        }
    }
}

/// Scores at one threshold.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThresholdScores {
    /// Threshold in pixels.
    pub threshold_px: f64,
    /// The same in centimetres at the evaluated resolution.
    pub threshold_cm: f64,
    /// Precision, recall, F1.
    #[serde(flatten)]
    pub rates: Rates,
}

/// The topology figure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TopologyScores {
    /// Ground-truth boundaries.
    pub gt_boundaries: usize,
    /// Those with exactly one predicted polyline assigned.
    pub correct: usize,
    /// `correct / gt_boundaries`.
    pub share_correct: Option<f64>,
    /// Predicted polylines near no ground-truth boundary.
    pub pred_unassigned: usize,
}

/// Event precision and recall with their counts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventScores {
    /// Predicted events.
    pub predicted: usize,
    /// Ground-truth events.
    pub ground_truth: usize,
    /// Matched.
    pub matched: usize,
    /// Rates.
    #[serde(flatten)]
    pub rates: Rates,
}

/// Fork and merge scores at one matching radius, with UrbanLaneGraph's split-detection figure
/// `TP / (TP + FP + FN)` for each.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RadiusEventScores {
    /// Matching radius in metres.
    pub radius_m: f64,
    /// Forks.
    pub forks: EventScores,
    /// Merges.
    pub merges: EventScores,
    /// Forks' `TP / (TP + FP + FN)`.
    pub fork_split_detection: Option<f64>,
    /// Merges' `TP / (TP + FP + FN)`.
    pub merge_split_detection: Option<f64>,
}

impl RadiusEventScores {
    fn from_counts(e: &crate::RadiusEvents) -> Self {
        Self {
            radius_m: e.radius_m,
            forks: event_scores(&e.forks),
            merges: event_scores(&e.merges),
            fork_split_detection: e.forks.split_detection(),
            merge_split_detection: e.merges.split_detection(),
        }
    }
}

/// Scores of a test set (or one image).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Images scored.
    pub images: usize,
    /// Resolution used to turn pixels into metres.
    pub metres_per_pixel: f64,
    /// `pooled` or `per_image_mean`.
    pub aggregation: String,
    /// Total predicted length in metres.
    pub pred_length_m: f64,
    /// Total ground-truth length in metres.
    pub gt_length_m: f64,
    /// Per-threshold scores.
    pub thresholds: Vec<ThresholdScores>,
    /// Topology.
    pub topology: TopologyScores,
    /// Fork events.
    pub forks: EventScores,
    /// Merge events.
    pub merges: EventScores,
    /// Forks and merges matched one to one at each radius of
    /// [`crate::MetricsConfig::event_radii_m`].
    #[serde(default)]
    pub events_by_radius: Vec<RadiusEventScores>,
}

fn ratio(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}

fn event_scores(e: &crate::EventCounts) -> EventScores {
    EventScores {
        predicted: e.predicted,
        ground_truth: e.ground_truth,
        matched: e.matched,
        rates: Rates::new(e.precision(), e.recall()),
    }
}

fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values.flatten() {
        s += v;
        n += 1;
    }
    (n > 0).then(|| s / n as f64)
}

impl Report {
    /// Scores from (pooled) counts.
    pub fn from_counts(c: &Counts, metres_per_pixel: f64) -> Self {
        Self {
            images: c.images,
            metres_per_pixel,
            aggregation: "pooled".into(),
            pred_length_m: c.pred_length_m,
            gt_length_m: c.gt_length_m,
            thresholds: c
                .thresholds
                .iter()
                .map(|t| ThresholdScores {
                    threshold_px: t.threshold_px,
                    threshold_cm: t.threshold_px * metres_per_pixel * 100.0,
                    rates: Rates::new(
                        ratio(t.pred_matched_m, c.pred_length_m),
                        ratio(t.gt_matched_m, c.gt_length_m),
                    ),
                })
                .collect(),
            topology: TopologyScores {
                gt_boundaries: c.gt_boundaries,
                correct: c.gt_topology_correct,
                share_correct: ratio(c.gt_topology_correct as f64, c.gt_boundaries as f64),
                pred_unassigned: c.pred_unassigned,
            },
            forks: event_scores(&c.forks),
            merges: event_scores(&c.merges),
            events_by_radius: c
                .events_by_radius
                .iter()
                .map(RadiusEventScores::from_counts)
                .collect(),
        }
    }

    /// Scores averaged over per-image reports (precision over images with predictions, recall
    /// over images with ground truth). Not the paper's protocol; for comparison.
    pub fn mean_of(per_image: &[Counts], metres_per_pixel: f64) -> Self {
        let mut total = Counts::default();
        for c in per_image {
            // Thresholds agree by construction of the evaluator.
            let _ = total.add(c);
        }
        let mut r = Self::from_counts(&total, metres_per_pixel);
        let reports: Vec<Report> = per_image
            .iter()
            .map(|c| Self::from_counts(c, metres_per_pixel))
            .collect();
        for (k, t) in r.thresholds.iter_mut().enumerate() {
            let p = mean(reports.iter().map(|x| x.thresholds[k].rates.precision));
            let rc = mean(reports.iter().map(|x| x.thresholds[k].rates.recall));
            t.rates = Rates {
                precision: p,
                recall: rc,
                f1: mean(reports.iter().map(|x| x.thresholds[k].rates.f1)),
            };
        }
        r.topology.share_correct = mean(reports.iter().map(|x| x.topology.share_correct));
        r.aggregation = "per_image_mean".into();
        r
    }

    /// The scores at a threshold (pixels), if it was evaluated.
    pub fn at(&self, threshold_px: f64) -> Option<&Rates> {
        self.thresholds
            .iter()
            .find(|t| t.threshold_px == threshold_px)
            .map(|t| &t.rates)
    }

    /// A markdown summary: Table 1 layout for this one row, then topology and events.
    pub fn to_markdown(&self, method: &str) -> String {
        let mut s = table1_markdown(&[(method, self)]);
        let pct = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{:.1}%", v * 100.0));
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "Topology: {} of {} ground-truth boundaries correct ({}); {} predicted polylines unassigned.",
            self.topology.correct,
            self.topology.gt_boundaries,
            pct(self.topology.share_correct),
            self.topology.pred_unassigned
        );
        for (name, e) in [("Forks", &self.forks), ("Merges", &self.merges)] {
            let _ = writeln!(
                s,
                "{name}: {} predicted, {} ground truth, {} matched (precision {}, recall {}).",
                e.predicted,
                e.ground_truth,
                e.matched,
                pct(e.rates.precision),
                pct(e.rates.recall)
            );
        }
        if !self.events_by_radius.is_empty() {
            let _ = writeln!(s);
            let _ = writeln!(
                s,
                "| events, one to one | fork P | fork R | fork TP/(TP+FP+FN) | merge P | merge R | merge TP/(TP+FP+FN) |"
            );
            let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
            for e in &self.events_by_radius {
                let _ = writeln!(
                    s,
                    "| within {} m | {} | {} | {} | {} | {} | {} |",
                    e.radius_m,
                    pct(e.forks.rates.precision),
                    pct(e.forks.rates.recall),
                    pct(e.fork_split_detection),
                    pct(e.merges.rates.precision),
                    pct(e.merges.rates.recall),
                    pct(e.merge_split_detection),
                );
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(
            s,
            "Images: {} ({}), predicted length {:.1} m, ground-truth length {:.1} m, {} m/px.",
            self.images,
            self.aggregation,
            self.pred_length_m,
            self.gt_length_m,
            self.metres_per_pixel
        );
        s
    }
}

impl Report {
    /// The mean over test sets, as the paper reports its three cross-validation splits:
    /// precision, recall and F1 at each threshold are the means of the sets' values (`None`
    /// where no set has one); topology and event counts are summed and their rates recomputed;
    /// lengths and images are summed. `None` for no reports or reports with other thresholds.
    pub fn mean_over_sets(reports: &[Report]) -> Option<Report> {
        let first = reports.first()?;
        if reports.iter().any(|r| {
            r.thresholds.len() != first.thresholds.len()
                || r.thresholds
                    .iter()
                    .zip(&first.thresholds)
                    .any(|(a, b)| a.threshold_px != b.threshold_px)
        }) {
            return None;
        }
        let mean = |vals: Vec<Option<f64>>| -> Option<f64> {
            let some: Vec<f64> = vals.into_iter().flatten().collect();
            (!some.is_empty()).then(|| some.iter().sum::<f64>() / some.len() as f64)
        };
        let thresholds = first
            .thresholds
            .iter()
            .enumerate()
            .map(|(k, t)| ThresholdScores {
                rates: Rates {
                    precision: mean(
                        reports
                            .iter()
                            .map(|r| r.thresholds[k].rates.precision)
                            .collect(),
                    ),
                    recall: mean(
                        reports
                            .iter()
                            .map(|r| r.thresholds[k].rates.recall)
                            .collect(),
                    ),
                    f1: mean(reports.iter().map(|r| r.thresholds[k].rates.f1).collect()),
                },
                ..*t
            })
            .collect();
        let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
        let (gt, correct, unassigned) = reports.iter().fold((0, 0, 0), |(g, c, u), r| {
            (
                g + r.topology.gt_boundaries,
                c + r.topology.correct,
                u + r.topology.pred_unassigned,
            )
        });
        let events = |pick: fn(&Report) -> &EventScores| {
            let (p, g, m) = reports.iter().map(pick).fold((0, 0, 0), |(p, g, m), e| {
                (p + e.predicted, g + e.ground_truth, m + e.matched)
            });
            EventScores {
                predicted: p,
                ground_truth: g,
                matched: m,
                rates: Rates::new(ratio(m, p), ratio(m, g)),
            }
        };
        Some(Report {
            images: reports.iter().map(|r| r.images).sum(),
            metres_per_pixel: first.metres_per_pixel,
            aggregation: format!("mean of {} test sets", reports.len()),
            pred_length_m: reports.iter().map(|r| r.pred_length_m).sum(),
            gt_length_m: reports.iter().map(|r| r.gt_length_m).sum(),
            thresholds,
            topology: TopologyScores {
                gt_boundaries: gt,
                correct,
                share_correct: ratio(correct, gt),
                pred_unassigned: unassigned,
            },
            forks: events(|r| &r.forks),
            merges: events(|r| &r.merges),
            events_by_radius: (0..first.events_by_radius.len())
                .filter(|&k| reports.iter().all(|r| r.events_by_radius.len() > k))
                .map(|k| {
                    let sum = |pick: fn(&RadiusEventScores) -> &EventScores| {
                        let mut c = crate::EventCounts::default();
                        for r in reports {
                            let e = pick(&r.events_by_radius[k]);
                            c.add(&crate::EventCounts {
                                predicted: e.predicted,
                                ground_truth: e.ground_truth,
                                matched: e.matched,
                            });
                        }
                        c
                    };
                    RadiusEventScores::from_counts(&crate::RadiusEvents {
                        radius_m: first.events_by_radius[k].radius_m,
                        forks: sum(|e| &e.forks),
                        merges: sum(|e| &e.merges),
                    })
                })
                .collect(),
        })
    }
}

/// The paper's Table 1 layout: one row per method, precision, recall and F1 (in percent) at each
/// threshold, the header giving pixels and centimetres. Rows must share thresholds.
pub fn table1_markdown(rows: &[(&str, &Report)]) -> String {
    let rows: Vec<(Vec<String>, &Report)> = rows
        .iter()
        .map(|(n, r)| (vec![n.to_string()], *r))
        .collect();
    scores_markdown(&["Method"], &rows)
}

/// [`table1_markdown`] with several label columns before the scores (the paper's Table 2: G,
/// M, R, S): each row gives one label per entry of `labels`.
pub fn scores_markdown(labels: &[&str], rows: &[(Vec<String>, &Report)]) -> String {
    let mut s = String::new();
    let Some((_, first)) = rows.first() else {
        return s;
    };
    let heads: Vec<String> = first
        .thresholds
        .iter()
        .map(|t| {
            format!(
                "{} px ({} cm)",
                t.threshold_px,
                (t.threshold_cm * 10.0).round() / 10.0
            )
        })
        .collect();
    let _ = write!(s, "|");
    for l in labels {
        let _ = write!(s, " {l} |");
    }
    for group in ["P", "R", "F1"] {
        for h in &heads {
            let _ = write!(s, " {group} @ {h} |");
        }
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "|{}{}",
        "---|".repeat(labels.len()),
        "---:|".repeat(3 * heads.len())
    );
    let pct = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{:.1}", v * 100.0));
    for (names, r) in rows {
        let _ = write!(s, "|");
        for n in names {
            let _ = write!(s, " {n} |");
        }
        for pick in [0, 1, 2] {
            for t in &r.thresholds {
                let v = [t.rates.precision, t.rates.recall, t.rates.f1][pick];
                let _ = write!(s, " {} |", pct(v));
            }
        }
        let _ = writeln!(s);
    }
    s
}
