//! A run over its items in three stages: decode (load and edit the next frames on a worker
//! thread, `--prefetch` ahead), composite (on the engine, here, the device and its
//! pipelines warm across frames), write (encode and commit on a writer thread); one JSON
//! line per item in `--log`.

use crate::edit::Edit;
use crate::run::{CompositeArgs, Composited, Engine, Item};
use anyhow::{Context, Result};
use epbr_core::LoadedScene;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

/// Milliseconds an item spent in each stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Stages {
    /// Reading, decoding and editing the input.
    pub load: f64,
    /// Compositing (upload, passes, download on the GPU).
    pub composite: f64,
    /// Encoding and committing the outputs.
    pub write: f64,
}

impl Stages {
    fn add(&mut self, o: Stages) {
        self.load += o.load;
        self.composite += o.composite;
        self.write += o.write;
    }
}

/// `--log FILE.jsonl` and `--stats FILE.json`: one JSON object per item on its own line,
/// appended (a rerun adds its lines; one frame gives a file that is one JSON object).
pub struct JsonLines {
    file: std::fs::File,
    flag: &'static str,
}

/// One line of the log.
#[derive(serde::Serialize)]
struct Record<'a> {
    input: String,
    output: String,
    /// done, skipped or failed.
    status: &'static str,
    error: Option<String>,
    ms: Stages,
    precision: Option<String>,
    pre_exposure: Option<f32>,
    shard: Option<&'a str>,
}

impl JsonLines {
    /// Refuse a `path` given to `flag` that is an input or an output of the run (before any
    /// work).
    pub fn check(flag: &str, path: &Path, inputs: &[PathBuf], outputs: &[PathBuf]) -> Result<()> {
        let key = crate::output::normalized(path);
        if inputs.contains(&key) || outputs.iter().any(|o| crate::output::normalized(o) == key) {
            crate::usage::usage_bail!("{flag} {}: is an input or output of this run", path.display());
        }
        Ok(())
    }

    /// Open `path` for appending (after [`JsonLines::check`]); its folder must exist.
    pub fn open(flag: &'static str, path: &Path) -> Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("{flag} {}: cannot open for appending", path.display()))?;
        Ok(Self { file, flag })
    }

    pub fn append(&mut self, value: &impl serde::Serialize) -> Result<()> {
        let mut line = serde_json::to_string(value)?;
        line.push('\n');
        // One write per line: lines of concurrent shards sharing a file do not interleave.
        self.file.write_all(line.as_bytes()).with_context(|| format!("{}: cannot write", self.flag))
    }
}

/// `--stats`: what one composited frame cost.
#[derive(serde::Serialize)]
pub struct FrameStats {
    /// The engine: the GPU adapter, or the CPU reference.
    pub adapter: String,
    /// Frame size in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// The frame's time: GPU timestamps summed where the adapter times passes, else the
    /// wall clock from encoding to the GPU going idle (CPU: the composite's wall clock).
    pub frame_ms: f64,
    /// Which clock `frame_ms` is: `gpu timestamps` or `wall clock`.
    pub frame_ms_from: &'static str,
    /// GPU memory the frame held: the compositor's intermediates and the uploaded scene
    /// with its outputs (`null` on the CPU).
    pub gpu_bytes_peak: Option<u64>,
    /// The compositor's part of it: its tables and the frame's intermediates (what an
    /// engine that holds its own G-buffer adds).
    pub compositor_bytes: Option<u64>,
    /// `compositor_bytes` by use: the split-sum tables, the pooled layers, the kernels,
    /// the tail's pyramid, … (empty on the CPU).
    pub compositor_memory: Vec<MemoryStats>,
    /// The GPU's intermediate precision for the frame (`null` on the CPU).
    pub precision: Option<String>,
    /// Composited with f32 layers because the frame is wider than f16 layers hold.
    pub f32_fallback: bool,
    /// The GPU's pre-exposure (`null` on the CPU).
    pub pre_exposure: Option<f32>,
    /// The frame's radiance range (`null` on the CPU).
    pub radiance_range: Option<epbr_core::exposure::RadianceRange>,
    /// Per dispatch: name, GPU ms (`null` where the adapter does not time passes),
    /// invocations, and the compulsory traffic (each bound texture read once per
    /// invocation, each storage texture written once).
    pub passes: Vec<PassStats>,
    /// The passes' traffic, summed (bytes).
    pub bytes_moved: u64,
    /// Every input read once and every output written once (bytes).
    pub floor_bytes: u64,
}

impl FrameStats {
    /// A frame made on the CPU by `adapter` in `frame_ms` of wall time.
    pub fn cpu(adapter: &str, width: usize, height: usize, frame_ms: f64) -> Self {
        Self {
            adapter: adapter.into(),
            width,
            height,
            frame_ms,
            frame_ms_from: "wall clock",
            gpu_bytes_peak: None,
            compositor_bytes: None,
            compositor_memory: Vec::new(),
            precision: None,
            f32_fallback: false,
            pre_exposure: None,
            radiance_range: None,
            passes: Vec::new(),
            bytes_moved: 0,
            floor_bytes: 0,
        }
    }
}

/// One use of the compositor's GPU memory in `--stats`.
#[derive(serde::Serialize)]
pub struct MemoryStats {
    /// What it holds.
    pub name: &'static str,
    /// Bytes.
    pub bytes: u64,
}

impl MemoryStats {
    /// The compositor's memory by use ([`epbr_gpu::Compositor::allocated_by_use`]).
    pub fn of(by_use: &[(&'static str, u64)]) -> Vec<Self> {
        by_use.iter().map(|&(name, bytes)| Self { name, bytes }).collect()
    }
}

/// One dispatch in `--stats`.
#[derive(serde::Serialize)]
pub struct PassStats {
    /// Entry point.
    pub name: &'static str,
    /// GPU milliseconds (`null` where the adapter does not time passes).
    pub ms: Option<f64>,
    /// Invocations.
    pub invocations: u64,
    /// Bytes read.
    pub bytes_read: u64,
    /// Bytes written.
    pub bytes_written: u64,
}

impl PassStats {
    /// One dispatch's compulsory traffic, with its GPU time where the adapter times passes.
    pub fn of(t: &epbr_gpu::PassTraffic, ms: Option<f64>) -> Self {
        Self { name: t.pass, ms, invocations: t.invocations, bytes_read: t.bytes_read, bytes_written: t.bytes_written }
    }
}

#[derive(serde::Serialize)]
struct StatsLine<'a> {
    input: String,
    output: String,
    #[serde(flatten)]
    stats: &'a FrameStats,
}

/// What a run did.
pub struct Summary {
    /// Items composited and written.
    pub done: usize,
    /// Items skipped (`--skip-existing`).
    pub skipped: usize,
    /// The errors of the items that failed, in order.
    pub failed: Vec<anyhow::Error>,
    /// Seconds from the first decode to the last commit (with `--prefetch`, opening the
    /// engine overlaps the first decode and is inside it).
    pub wall_s: f64,
    /// Stage milliseconds summed over the items done.
    pub stages: Stages,
    /// `--prefetch`.
    pub prefetch: usize,
}

impl Summary {
    /// Frames per second and each stage's share.
    pub fn throughput(&self) -> String {
        let s = self.stages;
        let total = (s.load + s.composite + s.write).max(1e-9);
        let share = |v: f64| 100.0 * v / total;
        format!(
            "{} frames in {:.2} s: {:.2} frames/s (--prefetch {}); stage time summed over frames: load {:.2} s ({:.0} %), composite {:.2} s ({:.0} %), write {:.2} s ({:.0} %)",
            self.done,
            self.wall_s,
            self.done as f64 / self.wall_s.max(1e-9),
            self.prefetch,
            s.load / 1e3,
            share(s.load),
            s.composite / 1e3,
            share(s.composite),
            s.write / 1e3,
            share(s.write)
        )
    }
}

/// An item after the decode stage.
enum Decoded {
    Skip,
    Loaded(Result<Box<LoadedScene>>, Stages),
}

/// An item after the composite stage.
enum Outcome {
    Skip,
    Failed(anyhow::Error, Stages),
    Ready(Box<(LoadedScene, Composited)>, Stages),
}

fn decode(item: &Item, args: &CompositeArgs, edits: &[Edit], quiet: bool) -> Decoded {
    if item.skip {
        return Decoded::Skip;
    }
    let t = Instant::now();
    let loaded = crate::run::prepare(&item.input, args, edits, quiet).map(Box::new);
    Decoded::Loaded(loaded, Stages { load: ms(t), ..Stages::default() })
}

fn composite(engine: &mut Engine, item: &Item, decoded: Decoded, layers: bool) -> Outcome {
    match decoded {
        Decoded::Skip => Outcome::Skip,
        Decoded::Loaded(Err(e), stages) => Outcome::Failed(e, stages),
        Decoded::Loaded(Ok(loaded), mut stages) => {
            let t = Instant::now();
            let result = engine
                .composite(&loaded.scene, &item.input, layers)
                .with_context(|| format!("compositing {}", item.input.display()));
            stages.composite = ms(t);
            match result {
                Ok(c) => Outcome::Ready(Box::new((*loaded, c)), stages),
                Err(e) => Outcome::Failed(e, stages),
            }
        }
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The writer stage: commits outputs, reports failures, keeps the log, the stats and the
/// tally.
struct Writer<'a> {
    args: &'a CompositeArgs,
    log: Option<JsonLines>,
    stats: Option<JsonLines>,
    shard: Option<String>,
    bar: Option<indicatif::ProgressBar>,
    single: bool,
    summary: Summary,
}

impl Writer<'_> {
    fn take(&mut self, item: &Item, outcome: Outcome) -> Result<()> {
        let (status, error, stages, frame) = match outcome {
            Outcome::Skip => {
                self.summary.skipped += 1;
                ("skipped", None, Stages::default(), None)
            }
            Outcome::Failed(e, stages) => {
                let (status, error) = self.fail(e);
                (status, error, stages, None)
            }
            Outcome::Ready(ready, mut stages) => {
                let (loaded, c) = *ready;
                let t = Instant::now();
                let written = crate::run::write_outputs(&item.out, &item.layers, &loaded, &c.layers, self.args);
                stages.write = ms(t);
                match written {
                    Ok(()) => {
                        self.summary.done += 1;
                        self.summary.stages.add(stages);
                        ("done", None, stages, Some(c.stats))
                    }
                    Err(e) => {
                        let (status, error) = self.fail(e);
                        (status, error, stages, Some(c.stats))
                    }
                }
            }
        };
        if let Some(b) = &self.bar {
            b.inc(1);
        }
        let (input, output) = (item.input.display().to_string(), item.out.display().to_string());
        if let (Some(stats), Some(f), "done") = (&mut self.stats, &frame, status) {
            stats.append(&StatsLine { input: input.clone(), output: output.clone(), stats: f })?;
        }
        match &mut self.log {
            Some(log) => log.append(&Record {
                input,
                output,
                status,
                error,
                ms: stages,
                precision: frame.as_ref().and_then(|f| f.precision.clone()),
                pre_exposure: frame.as_ref().and_then(|f| f.pre_exposure),
                shard: self.shard.as_deref(),
            }),
            None => Ok(()),
        }
    }

    fn fail(&mut self, e: anyhow::Error) -> (&'static str, Option<String>) {
        let msg = format!("{e:#}");
        if !self.single {
            match &self.bar {
                Some(b) => b.println(format!("failed: {msg}")),
                None => eprintln!("failed: {msg}"),
            }
        }
        self.summary.failed.push(e);
        ("failed", Some(msg))
    }
}

/// What the writer appends to.
pub struct Files {
    /// `--log`.
    pub log: Option<JsonLines>,
    /// `--stats`.
    pub stats: Option<JsonLines>,
    /// The shard, for the log.
    pub shard: Option<String>,
}

/// Composite every item on the engine `open` opens; `single`: OUT is one image (no
/// progress bar, the caller reports the error). With `--prefetch`, the engine is opened
/// while the first frame decodes: opening a device, building the compositor's tables and
/// reading a frame take similar times, and neither waits for the other. Returns the tally
/// and the engine.
pub fn run(
    items: &[Item],
    args: &CompositeArgs,
    open: impl FnOnce() -> Result<Engine>,
    edits: &[Edit],
    files: Files,
    single: bool,
) -> Result<(Summary, Engine)> {
    let bar = (!single && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(items.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let quiet = bar.is_some();
    let layers = args.layers.is_some();
    let summary = Summary {
        done: 0,
        skipped: 0,
        failed: Vec::new(),
        wall_s: 0.0,
        stages: Stages::default(),
        prefetch: args.prefetch,
    };
    let mut writer = Writer { args, log: files.log, stats: files.stats, shard: files.shard, bar, single, summary };
    let mut start = Instant::now();
    let engine = if args.prefetch == 0 {
        let mut engine = open()?;
        start = Instant::now();
        for item in items {
            if let Some(b) = &writer.bar {
                b.set_message(item.input.display().to_string());
            }
            let outcome = composite(&mut engine, item, decode(item, args, edits, quiet), layers);
            writer.take(item, outcome)?;
        }
        engine
    } else {
        std::thread::scope(|scope| -> Result<Engine> {
            let (decoded_tx, decoded_rx) = mpsc::sync_channel::<Decoded>(args.prefetch);
            let (outcome_tx, outcome_rx) = mpsc::sync_channel::<Outcome>(1);
            scope.spawn(move || {
                for item in items {
                    // The receiver hangs up only when the run stops early.
                    if decoded_tx.send(decode(item, args, edits, quiet)).is_err() {
                        break;
                    }
                }
            });
            let writer = &mut writer;
            let written = scope.spawn(move || -> Result<()> {
                for (item, outcome) in items.iter().zip(outcome_rx) {
                    if let Some(b) = &writer.bar {
                        b.set_message(item.input.display().to_string());
                    }
                    writer.take(item, outcome)?;
                }
                Ok(())
            });
            let mut engine = open()?;
            for (item, decoded) in items.iter().zip(decoded_rx) {
                if outcome_tx.send(composite(&mut engine, item, decoded, layers)).is_err() {
                    break;
                }
            }
            drop(outcome_tx);
            written.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))??;
            Ok(engine)
        })?
    };
    if let Some(b) = writer.bar.take() {
        b.finish_and_clear();
    }
    writer.summary.wall_s = start.elapsed().as_secs_f64();
    Ok((writer.summary, engine))
}
