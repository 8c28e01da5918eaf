//! The figures drawn from results, one file each: which rows of the sweep's tables make its
//! curves or bars, how they are labelled and coloured, and its caption. `report::FIGURES`
//! lists them with their sweeps and checks.

pub mod behaviour;
pub mod curriculum;
pub mod global_view;
pub mod local_view;
pub mod masking;
pub mod opposite;
pub mod transfer;

use std::path::Path;

use anyhow::Result;
use polars::prelude::DataFrame;

use super::plot::{Content, Panel, panels_size, save};
use super::{BINS, Loaded, Source, Table, column_strings, load};
use crate::world::Level;

/// What a figure is drawn from, and where to (`stem`.png and .svg; nothing is drawn without).
pub struct Input<'a> {
    pub sweep_file: &'a Path,
    pub source: &'a Source,
    pub profile: Option<&'a str>,
    /// Only the jobs of these seeds; empty: every job.
    pub seeds: &'a [u64],
    pub stem: Option<&'a Path>,
    /// The notes of the data loaded (`Loaded::notes`), gathered for whoever draws the figure.
    pub notes: std::cell::RefCell<Vec<String>>,
}

impl Input<'_> {
    fn load(&self) -> Result<Loaded> {
        let mut loaded = load(self.sweep_file, self.source, self.profile, self.seeds)?;
        self.notes.borrow_mut().append(&mut loaded.notes);
        Ok(loaded)
    }
}

/// A figure of learning curves (2, 3, 4, opposite): `panels` makes its panels from the binned
/// episodes and their channels and levels columns; then the caption and the drawing. x is
/// training steps, or with `within_level` the steps within each level.
fn curve_figure(
    input: &Input,
    title: &str,
    within_level: bool,
    panels: impl FnOnce(&DataFrame, &[String], &[Level], &mut Table) -> Result<Vec<Panel>>,
) -> Result<Table> {
    let data = input.load()?;
    let e = &data.curves;
    let channels = column_strings(e, "channels")?;
    let levels: Vec<Level> = column_strings(e, "level")?
        .iter()
        .map(|l| {
            l.parse().map_err(|_| {
                anyhow::anyhow!(
                    "{}: the curves table holds an unknown level `{l}`",
                    input.sweep_file.display()
                )
            })
        })
        .collect::<Result<_>>()?;
    let mut table = Table::default();
    let panels = panels(e, &channels, &levels, &mut table)?;
    let seeds = table.0.iter().map(|r| r.value.seeds).max().unwrap_or(0);
    let caption = format!(
        "{title}. x: {}. each point: mean steps to goal of the episodes ending in a window of 1/{BINS} of training; line: mean over seeds; band: 95% bootstrap interval over seeds ({seeds} seed{}).",
        if within_level {
            "steps within the level"
        } else {
            "training steps"
        },
        if seeds == 1 { "" } else { "s" }
    );
    if let Some(stem) = input.stem {
        save(
            stem,
            &caption,
            &Content::Panels(&panels),
            panels_size(panels.len()),
        )?;
    }
    Ok(table)
}
