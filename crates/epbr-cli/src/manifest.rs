//! `--manifest FILE`: a dataset as a list of inputs, and `--shard`: which of them this
//! process composites.
//!
//! A manifest has one input per line (a channel folder or a multilayer EXR), optionally a
//! TAB and the output's path relative to the output folder. Blank lines and lines whose
//! first non-blank character is `#` are skipped. Relative inputs are relative to the
//! manifest's folder.

use crate::usage::usage_bail;
use anyhow::{Context, Result};
use std::path::{Component, Path, PathBuf};

/// One entry of a manifest.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// 1-based line number in the manifest.
    pub line: usize,
    /// Its position among the manifest's entries (0-based): what `--shard` partitions.
    pub index: usize,
    /// The input (resolved against the manifest's folder).
    pub input: PathBuf,
    /// The output, relative to the output folder.
    pub output: PathBuf,
}

/// Read `path`. Outputs without a name are `<input name>.<ext>` (a folder's whole name, a
/// file's stem, as for a batch); two entries with one output are refused, naming both
/// lines.
pub fn read(path: &Path, ext: &str) -> Result<Vec<Entry>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("{}: cannot read the manifest", path.display()))?;
    parse(&text, path, ext)
}

/// Parse a manifest's text; `path` names it in messages and anchors relative inputs.
pub fn parse(text: &str, path: &Path, ext: &str) -> Result<Vec<Entry>> {
    let base = crate::output::folder_of(path);
    let mut entries: Vec<Entry> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let mut fields = raw.split('\t');
        let input = fields.next().unwrap_or_default().trim();
        let output = fields.next().map(str::trim).filter(|s| !s.is_empty());
        if fields.next().is_some() {
            usage_bail!("{}:{line}: more than two TAB-separated fields (input, then output)", path.display());
        }
        if input.is_empty() {
            usage_bail!("{}:{line}: no input before the TAB", path.display());
        }
        let input = Path::new(input);
        let input = if input.is_absolute() { input.to_path_buf() } else { base.join(input) };
        let output = match output {
            Some(o) => {
                let o = PathBuf::from(o);
                let ok_ext =
                    o.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr") || e.eq_ignore_ascii_case("png"));
                if !ok_ext {
                    usage_bail!("{}:{line}: output {}: must end in .exr or .png", path.display(), o.display());
                }
                if !o.components().all(|c| matches!(c, Component::Normal(_))) {
                    usage_bail!(
                        "{}:{line}: output {}: must be a path inside the output folder (no '..', not absolute)",
                        path.display(),
                        o.display()
                    );
                }
                o
            }
            None => PathBuf::from(format!("{}.{ext}", crate::run::stem(&input))),
        };
        if let Some(other) = entries.iter().find(|e| e.output == output) {
            usage_bail!(
                "{}:{line}: output {} is also line {}'s; give one of them an output name after a TAB",
                path.display(),
                output.display(),
                other.line
            );
        }
        entries.push(Entry { line, index: entries.len(), input, output });
    }
    if entries.is_empty() {
        usage_bail!("{}: the manifest lists no inputs", path.display());
    }
    Ok(entries)
}

/// Which part of a manifest a process composites: entry `k` belongs to shard `k mod count`
/// (round robin over the entries in manifest order, so shards differ in size by at most
/// one and neighbouring entries, often similar frames, spread over the shards).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: u64,
    /// How many shards.
    pub count: u64,
}

impl Shard {
    /// Whether entry `index` (0-based, in manifest order) is this shard's.
    pub fn contains(&self, index: usize) -> bool {
        index as u64 % self.count == self.index
    }

    /// `I/N` (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Self> {
        let Some((i, n)) = s.split_once('/') else {
            usage_bail!("--shard {s}: give I/N (0 ≤ I < N) or auto");
        };
        let (Ok(index), Ok(count)) = (i.trim().parse::<u64>(), n.trim().parse::<u64>()) else {
            usage_bail!("--shard {s}: I and N must be whole numbers");
        };
        Self::new(index, count).with_context(|| format!("--shard {s}"))
    }

    fn new(index: u64, count: u64) -> Result<Self> {
        if count == 0 || index >= count {
            usage_bail!("shard {index} of {count}: need 0 ≤ I < N");
        }
        Ok(Self { index, count })
    }

    /// The shard a cluster scheduler assigned, from `var` (the environment): a Slurm job
    /// array (`SLURM_ARRAY_TASK_ID` with `SLURM_ARRAY_TASK_COUNT`, or with
    /// `SLURM_ARRAY_TASK_MIN`/`MAX`) or a Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`
    /// with `EPBR_SHARD_COUNT`). Returns the shard and a sentence saying where it came from.
    pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<(Self, String)> {
        let num = |name: &str| -> Result<Option<u64>> {
            match var(name) {
                None => Ok(None),
                Some(v) => match v.trim().parse::<u64>() {
                    Ok(n) => Ok(Some(n)),
                    Err(_) => usage_bail!("--shard auto: {name}={v:?} is not a whole number"),
                },
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            if let Some(count) = num("SLURM_ARRAY_TASK_COUNT")? {
                let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
                let shard = Self::new(id.saturating_sub(min), count).with_context(|| {
                    format!("--shard auto: SLURM_ARRAY_TASK_ID={id}, SLURM_ARRAY_TASK_MIN={min}, SLURM_ARRAY_TASK_COUNT={count}")
                })?;
                let said = format!(
                    "shard {}/{} from SLURM_ARRAY_TASK_ID={id} (minus SLURM_ARRAY_TASK_MIN={min}) of SLURM_ARRAY_TASK_COUNT={count}",
                    shard.index, shard.count
                );
                return Ok((shard, said));
            }
            if let (Some(min), Some(max)) = (num("SLURM_ARRAY_TASK_MIN")?, num("SLURM_ARRAY_TASK_MAX")?) {
                let shard = Self::new(id.saturating_sub(min), (max + 1).saturating_sub(min))
                    .with_context(|| format!("--shard auto: SLURM_ARRAY_TASK_ID={id} outside {min}..={max}"))?;
                let said = format!(
                    "shard {}/{} from SLURM_ARRAY_TASK_ID={id} in SLURM_ARRAY_TASK_MIN..MAX={min}..{max}",
                    shard.index, shard.count
                );
                return Ok((shard, said));
            }
            usage_bail!("--shard auto: SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor SLURM_ARRAY_TASK_MIN/MAX");
        }
        if let Some(id) = num("JOB_COMPLETION_INDEX")? {
            let Some(count) = num("EPBR_SHARD_COUNT")? else {
                usage_bail!(
                    "--shard auto: JOB_COMPLETION_INDEX is set but EPBR_SHARD_COUNT (the Job's completions) is not"
                );
            };
            let shard = Self::new(id, count)
                .with_context(|| format!("--shard auto: JOB_COMPLETION_INDEX={id}, EPBR_SHARD_COUNT={count}"))?;
            let said =
                format!("shard {id}/{count} from JOB_COMPLETION_INDEX={id} of EPBR_SHARD_COUNT={count} (Kubernetes)");
            return Ok((shard, said));
        }
        usage_bail!(
            "--shard auto: no scheduler found (SLURM_ARRAY_TASK_ID, or JOB_COMPLETION_INDEX with EPBR_SHARD_COUNT); give --shard I/N"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
    }

    #[test]
    fn a_manifest_has_comments_outputs_and_relative_inputs() {
        let text = "# frames\n\nscenes/a\tout/a.png\n/abs/b.exr\n  # indented comment\nc.v1\n";
        let e = parse(text, Path::new("/data/list.txt"), "exr").expect("parse");
        assert_eq!(e.len(), 3);
        assert_eq!((e[0].line, e[0].index), (3, 0));
        assert_eq!(e[0].input, PathBuf::from("/data/scenes/a"));
        assert_eq!(e[0].output, PathBuf::from("out/a.png"));
        assert_eq!(e[1].input, PathBuf::from("/abs/b.exr"));
        assert_eq!(e[1].output, PathBuf::from("b.exr"));
        // A folder keeps its dotted name (no such folder here: the name's stem is used).
        assert_eq!(e[2].line, 6);
    }

    #[test]
    fn bad_manifests_are_refused_naming_the_line() {
        let path = Path::new("m.txt");
        for (text, says) in [
            ("a\nb/a\n", "m.txt:2: output a.exr is also line 1's"),
            ("a\tx.exr\nb\tx.exr\n", "m.txt:2: output x.exr is also line 1's"),
            ("a\tx.tif\n", "m.txt:1: output x.tif: must end in .exr or .png"),
            ("a\t../x.exr\n", "m.txt:1: output ../x.exr: must be a path inside"),
            ("a\t/x.exr\n", "must be a path inside"),
            ("a\tx.exr\tmore\n", "m.txt:1: more than two"),
            ("\tx.exr\n", "m.txt:1: no input"),
            ("# nothing\n\n", "lists no inputs"),
        ] {
            let err = format!("{:#}", parse(text, path, "exr").expect_err(text));
            assert!(err.contains(says), "{text:?}: {err}");
        }
    }

    #[test]
    fn shards_partition_the_entries() {
        for count in 1..7u64 {
            for n in 0..20usize {
                let owners: Vec<u64> = (0..count).filter(|&i| Shard { index: i, count }.contains(n)).collect();
                assert_eq!(owners.len(), 1, "entry {n} of {count} shards: {owners:?}");
            }
        }
        assert_eq!(Shard::parse("2/3").expect("2/3"), Shard { index: 2, count: 3 });
        for bad in ["3/3", "0/0", "1", "a/2", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_come_from_slurm_or_kubernetes() {
        let (s, said) =
            Shard::from_env(env(&[("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_COUNT", "3")])).expect("slurm");
        assert_eq!(s, Shard { index: 2, count: 3 });
        assert!(said.contains("SLURM_ARRAY_TASK_ID=2"), "{said}");
        // An array 5-7 (three tasks).
        let (s, _) = Shard::from_env(env(&[
            ("SLURM_ARRAY_TASK_ID", "6"),
            ("SLURM_ARRAY_TASK_MIN", "5"),
            ("SLURM_ARRAY_TASK_MAX", "7"),
        ]))
        .expect("slurm min/max");
        assert_eq!(s, Shard { index: 1, count: 3 });
        let (s, said) = Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "0"), ("EPBR_SHARD_COUNT", "4")])).expect("k8s");
        assert_eq!(s, Shard { index: 0, count: 4 });
        assert!(said.contains("Kubernetes"), "{said}");
        for bad in [
            vec![],
            vec![("SLURM_ARRAY_TASK_ID", "1")],
            vec![("SLURM_ARRAY_TASK_ID", "3"), ("SLURM_ARRAY_TASK_COUNT", "3")],
            vec![("JOB_COMPLETION_INDEX", "1")],
            vec![("JOB_COMPLETION_INDEX", "x"), ("EPBR_SHARD_COUNT", "2")],
        ] {
            assert!(Shard::from_env(env(&bad)).is_err(), "{bad:?}");
        }
    }
}
