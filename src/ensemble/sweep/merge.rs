//! Merging shard folders (`fibernet merge`): the folders that `fibernet sweep --shard I/N` wrote
//! (e.g. the tasks of a Slurm array) combined into one new folder, refusing folders of different
//! scenes and duplicate realizations; the merged record log is sorted by realization key, so it
//! does not depend on the order of the inputs.

use super::{claim_dir, first_difference, SweepSpec, SCENE_FILE};
use crate::ensemble::{self, Shard};
use crate::run::record::Record;
use anyhow::{bail, Context, Result};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Combines shard folders into `out`, refusing different scenes and duplicate realizations.
/// Returns the merged records.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<Vec<Record>> {
    if inputs.is_empty() {
        bail!("merge needs at least one input folder");
    }
    let mut spec0: Option<(PathBuf, SweepSpec)> = None;
    let mut seen = BTreeSet::new();
    let mut lines = Vec::new();
    let mut all = Vec::new();
    for dir in inputs {
        let spec = SweepSpec::from_folder(dir)
            .with_context(|| format!("{} is not a sweep folder", dir.display()))?;
        // An input still being written would be merged half done.
        if let Some(holder) = super::writer_of(dir)? {
            bail!(
                "{} is still being written by a sweep ({holder}): merge it when that sweep has ended",
                dir.display()
            );
        }
        // One read up to the last complete line: a consistent snapshot (`lock.rs`).
        let records = ensemble::read_record_lines(&dir.join(ensemble::RECORDS_FILE))?;
        match &spec0 {
            None => spec0 = Some((dir.clone(), spec)),
            Some((d0, s0)) => {
                if s0.identity() != spec.identity() {
                    bail!(
                        "{} and {} hold different scenes ({}): refusing to merge",
                        d0.display(),
                        dir.display(),
                        first_difference(&s0.identity(), &spec.identity())
                    );
                }
                if let (Some(a), Some(b)) = (&s0.factorization, &spec.factorization) {
                    if a != b {
                        bail!(
                            "{} and {} were made with different factorisations ({a} vs {b}): refusing to merge",
                            d0.display(),
                            dir.display(),
                        );
                    }
                }
                if s0.accuracy() != spec.accuracy() {
                    bail!(
                        "{} and {} judged their records at different accuracy targets ({} vs {}): refusing to merge",
                        d0.display(),
                        dir.display(),
                        s0.accuracy(),
                        spec.accuracy()
                    );
                }
            }
        }
        for (line, r) in records {
            let key = ensemble::record_key(&r)
                .ok_or_else(|| anyhow::anyhow!("{}: a record has no scene keys", dir.display()))?;
            if !seen.insert(key.clone()) {
                bail!(
                    "duplicate realization {key} (again in {}): refusing to merge",
                    dir.display()
                );
            }
            lines.push((key, line));
            all.push(r);
        }
    }
    let (_, spec) = spec0.expect("at least one input");
    if out.join(ensemble::RECORDS_FILE).exists() {
        bail!(
            "{} already holds records: merge into a new folder",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let _lock = super::lock_folder(out)?;
    claim_dir(out, &spec, Shard::ALL)?;
    lines.sort();
    let mut text = String::new();
    for (_, l) in &lines {
        text.push_str(l);
        text.push('\n');
    }
    crate::io::write(&out.join(ensemble::RECORDS_FILE), text.as_bytes())?;
    Ok(all)
}

/// `fibernet merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Shard folders written by `fibernet sweep --shard I/N`.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// New folder for the merged records (and their summary).
    #[arg(long)]
    pub out: PathBuf,
    /// Do not summarise the merged records.
    #[arg(long)]
    pub no_summary: bool,
    #[command(flatten)]
    pub summary: crate::ensemble::summary::SummaryArgs,
}

/// Runs `fibernet merge`.
pub fn cmd_merge(a: &MergeArgs) -> Result<()> {
    let records = merge(&a.inputs, &a.out)?;
    eprintln!(
        "merged {} records from {} folders into {}",
        records.len(),
        a.inputs.len(),
        a.out.display()
    );
    if !a.no_summary {
        let spec = SweepSpec::from_file(&a.out.join(SCENE_FILE))?;
        let o = a.summary.options_at(spec.accuracy())?;
        crate::ensemble::summary::summarize(&records, &o).write(&a.out)?;
    }
    Ok(())
}
