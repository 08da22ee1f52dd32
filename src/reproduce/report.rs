//! The reproduction's outputs: rows of numbers, Tables I-III as markdown (our values beside the paper's,
//! the protocol named on every row), Table III also as CSV, `results.json` and `report.md`.

use super::paper::PaperValue;
use super::{DataInfo, DataKind, Evaluated, Row};
use crate::{Error, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What a row is measured on and what it stands beside.
#[derive(Clone, Copy)]
pub struct RowContext<'a> {
    pub table: &'a str,
    pub dataset: &'a str,
    pub split: &'a str,
    pub network: crate::model::Arch,
    pub variant: &'a str,
    pub data: &'a DataInfo,
    pub paper_accuracy: Option<PaperValue>,
    pub paper_ms: Option<PaperValue>,
}

/// The compat and strict rows of one evaluated run.
pub fn rows_of(cx: &RowContext, e: &Evaluated) -> Vec<Row> {
    [&e.compat, &e.strict]
        .into_iter()
        .map(|ev| Row {
            table: cx.table.to_string(),
            dataset: cx.dataset.to_string(),
            split: cx.split.to_string(),
            network: cx.network,
            protocol: ev.protocol.name().to_string(),
            variant: cx.variant.to_string(),
            accuracy: 100.0 * ev.summary.accuracy,
            ms_per_image: ev.network_ms_per_image,
            paper_accuracy: cx.paper_accuracy.map(|p| p.value),
            paper_ms: cx.paper_ms.map(|p| p.value),
            paper_source: cx
                .paper_accuracy
                .map(|p| format!("Table {}, {}", p.table, p.row)),
            beyond_paper: super::paper::beyond_paper(cx.split),
            data: cx.data.kind,
            dataset_fingerprint: cx.data.fingerprint.clone(),
            steps: e.train.steps,
            images_seen: e.train.images_seen,
            sweep: ev
                .summary
                .sweep
                .iter()
                .map(|p| 100.0 * p.accuracy)
                .collect(),
            test_images: ev.summary.images,
            parameters: e.train.parameters,
            epochs: e.train.epochs,
            run: e.run.display().to_string(),
            cached: ev.cached_at.clone(),
        })
        .collect()
}

/// The dataset column: the name, marked where the data were generated.
fn dataset_cell(r: &Row) -> String {
    match r.data {
        DataKind::Real => r.dataset.clone(),
        DataKind::Synthetic => format!("{} (generated)", r.dataset),
    }
}

/// The split column: the name, marked where the paper has no such row.
fn split_cell(r: &Row) -> String {
    if r.beyond_paper {
        format!("{} (beyond the paper)", r.split)
    } else {
        r.split.clone()
    }
}

/// The paper column: the value and the row it comes from.
fn paper_cell(r: &Row) -> String {
    match (r.paper_accuracy, &r.paper_source) {
        (Some(v), Some(src)) => format!("{v:.1} ({src})"),
        (Some(v), None) => format!("{v:.1}"),
        _ => "–".to_string(),
    }
}

/// A header line for a table's rows: which data they were measured on.
fn data_line(rows: &[&Row]) -> String {
    let mut kinds: Vec<String> = rows
        .iter()
        .map(|r| match r.data {
            DataKind::Real => format!("real {} data", layout_name(&r.dataset)),
            DataKind::Synthetic => {
                format!(
                    "generated {}-layout data (not the real dataset)",
                    layout_name(&r.dataset)
                )
            }
        })
        .collect();
    kinds.dedup();
    if kinds.is_empty() {
        return String::new();
    }
    format!("Measured on {}.\n\n", kinds.join(" and "))
}

fn layout_name(dataset: &str) -> String {
    let mut c = dataset.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// An accuracy cell, marked when the number was taken from the cache.
fn accuracy(r: &Row) -> String {
    match &r.cached {
        Some(at) => format!("{:.1} (cached: computed {at})", r.accuracy),
        None => format!("{:.1}", r.accuracy),
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
}

/// Table I or II: one line a (dataset, split, network, protocol).
pub fn dataset_table(rows: &[Row], table: &str) -> String {
    let rows: Vec<&Row> = rows.iter().filter(|r| r.table == table).collect();
    let mut s = data_line(&rows);
    s.push_str("| dataset | split | network | protocol | accuracy % | IoU 0.25 / 0.30 / 0.35 / 0.40 % | test images | parameters | optimiser steps | images seen | network ms / image (this CPU) | paper accuracy % (table, row) | paper ms (RTX 3090) |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let sweep: Vec<String> = r.sweep.iter().map(|a| format!("{a:.1}")).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} | {} | {} |",
            dataset_cell(r),
            split_cell(r),
            r.network.title(),
            r.protocol,
            accuracy(r),
            sweep.join(" / "),
            r.test_images,
            r.parameters,
            r.steps,
            r.images_seen,
            r.ms_per_image,
            paper_cell(r),
            opt(r.paper_ms, 0)
        );
    }
    s
}

/// Table III: one line a (dataset, variant, protocol).
pub fn ablation_table(rows: &[Row]) -> String {
    let rows: Vec<&Row> = rows.iter().filter(|r| r.table == "III").collect();
    let mut s = data_line(&rows);
    s.push_str("| dataset | split | variant | protocol | accuracy % | paper accuracy % (table, row) | network ms / image (this CPU) | paper ms (RTX 3090) | parameters | epochs | optimiser steps | images seen |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} |",
            dataset_cell(r),
            r.split,
            r.variant,
            r.protocol,
            accuracy(r),
            paper_cell(r),
            r.ms_per_image,
            opt(r.paper_ms, 0),
            r.parameters,
            r.epochs,
            r.steps,
            r.images_seen
        );
    }
    s
}

/// Table III as CSV.
pub fn ablation_csv(rows: &[Row]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let header = [
        "dataset",
        "split",
        "variant",
        "protocol",
        "accuracy",
        "paper_accuracy",
        "ms_per_image",
        "paper_ms",
        "parameters",
        "epochs",
        "steps",
        "images_seen",
        "data",
        "dataset_fingerprint",
        "paper_source",
    ];
    let err = |e: csv::Error| Error::Invalid(format!("cannot write the table: {e}"));
    w.write_record(header).map_err(err)?;
    for r in rows.iter().filter(|r| r.table == "III") {
        w.write_record([
            r.dataset.clone(),
            r.split.clone(),
            r.variant.clone(),
            r.protocol.clone(),
            format!("{:.2}", r.accuracy),
            r.paper_accuracy
                .map_or(String::new(), |v| format!("{v:.1}")),
            format!("{:.3}", r.ms_per_image),
            r.paper_ms.map_or(String::new(), |v| format!("{v:.0}")),
            r.parameters.to_string(),
            r.epochs.to_string(),
            r.steps.to_string(),
            r.images_seen.to_string(),
            match r.data {
                DataKind::Real => "real".to_string(),
                DataKind::Synthetic => "synthetic".to_string(),
            },
            r.dataset_fingerprint.clone(),
            r.paper_source.clone().unwrap_or_default(),
        ])
        .map_err(err)?;
    }
    w.into_inner()
        .map_err(|e| Error::Invalid(format!("cannot write the table: {e}")))
}

const PROTOCOLS: &str = "`compat` = the reference pipeline's protocol (label-centred crops, raster IoU, \
the reference's decoding, and the checkpoint of the epoch that scored best on the test set itself); \
`strict` = the corrected one (centre crops, exact IoU, wrap-safe decoding, the last epoch's checkpoint: \
nothing is chosen on the test set). Both rows of a pair come from one training. Milliseconds are the \
network alone, per image, on this machine's CPU; the paper's are on an RTX 3090.";

/// Writes `table3.md` and `table3.csv` (for `cfra ablate`).
pub fn write_ablation(out: &Path, rows: &[Row]) -> Result<()> {
    let md = format!(
        "# Table III: ablation\n\n{PROTOCOLS}\n\n{}",
        ablation_table(rows)
    );
    crate::error::write_atomic(&out.join("table3.md"), md.as_bytes())?;
    crate::error::write_atomic(&out.join("table3.csv"), &ablation_csv(rows)?)
}

/// Writes `report.md`, `results.json` and `table3.csv`; returns the report's path.
pub fn write_report(
    out: &Path,
    title: &str,
    outcome: &super::Outcome,
    config_text: &str,
) -> Result<PathBuf> {
    let rows = &outcome.rows;
    let provenance = if rows.iter().any(|r| r.cached.is_some()) {
        "numbers marked `cached` were computed by an earlier run with the same settings, data and build \
         (the time says when); every other number was computed by this run"
    } else {
        "every number below was computed by this run"
    };
    let mut md = format!(
        "# {title}\n\nWritten by `cfra reproduce` {}; {provenance}.\n\n{PROTOCOLS}\n\n",
        crate::build_id()
    );
    let tables = [
        (
            "I",
            "Table I: Cornell (and multi-object)",
            dataset_table(rows, "I"),
        ),
        ("II", "Table II: Jacquard", dataset_table(rows, "II")),
        ("III", "Table III: ablation", ablation_table(rows)),
    ];
    for (k, (table, head, body)) in tables.into_iter().enumerate() {
        let _ = write!(md, "{}## {head}\n\n", if k > 0 { "\n" } else { "" });
        if rows.iter().any(|r| r.table == table) {
            md.push_str(&body);
        } else {
            md.push_str("Not in this configuration.\n");
        }
    }
    if !outcome.figures.is_empty() {
        md.push_str("\n## Figures\n\n");
        for (caption, path) in &outcome.figures {
            let rel = path.strip_prefix(out).unwrap_or(path);
            let _ = writeln!(md, "{caption}\n\n![{caption}]({})\n", rel.display());
        }
    }
    if !outcome.notes.is_empty() {
        md.push_str("\n## Notes\n\n");
        for n in &outcome.notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    let _ = write!(
        md,
        "\n## Configuration\n\n```toml\n{}\n```\n",
        config_text.trim()
    );
    let report = out.join("report.md");
    crate::error::write_atomic(&report, md.as_bytes())?;
    let json =
        serde_json::to_string_pretty(&serde_json::json!({ "rows": rows })).expect("rows serialise");
    crate::error::write_atomic(&out.join("results.json"), json.as_bytes())?;
    crate::error::write_atomic(&out.join("table3.csv"), &ablation_csv(rows)?)?;
    Ok(report)
}
