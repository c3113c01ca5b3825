//! The report's moving-objects section: what each estimator did with the
//! observations of moving objects, of objects at rest and of the static
//! world ([`crate::moving_objects`]).

use super::doc::Block;
use super::sections::ReportInputs;
use crate::moving_objects::ClassCounts;

/// Empty without moving objects.
pub(super) fn moving_objects_section(r: &ReportInputs) -> Vec<Block> {
    let s = r.summary;
    let with: Vec<&String> = r
        .ids
        .iter()
        .filter(|id| s.estimators[*id].moving_objects.is_some())
        .collect();
    if with.is_empty() {
        return Vec::new();
    }
    let cell = |c: &ClassCounts| {
        if c.fed == 0 {
            "—".to_string()
        } else {
            format!(
                "{} · {:.1} % used · {:.1} % χ²-rejected",
                c.fed,
                c.used_pct(),
                c.rejected_pct()
            )
        }
    };
    let rows = with
        .iter()
        .map(|id| {
            let m = s.estimators[*id].moving_objects.expect("filtered");
            vec![
                format!("`{id}`"),
                cell(&m.moving),
                cell(&m.resting),
                cell(&m.world),
            ]
        })
        .collect();
    vec![
        Block::Heading(2, "Moving objects".into()),
        Block::Table(
            vec![
                "estimator".into(),
                "on moving objects".into(),
                "on objects at rest".into(),
                "static world".into(),
            ],
            rows,
        ),
        Block::Para(format!(
            "Observations fed to each estimator, summed over the {} run(s) the statistics cover, by what they are of (the simulator's truth labels on the feature-level camera; on the rendered camera, the rendered depth back-projected onto the objects' surfaces): *used* counts those in tracks the update accepted, *χ²-rejected* those in tracks the χ² gate refused; the rest never reached the gate (too few observations in the window, triangulation, the depth gate). A filter that keeps moving points out of its update keeps the first column's *used* share low.",
            s.estimators[with[0]].statistics_runs
        )),
    ]
}
