//! The `knnmi` command line: `knnmi mi`, `knnmi select` and `knnmi columns`.
//!
//! [`run`] is the whole program: the `knnmi` binary calls it with the process arguments,
//! and the Python extension calls it for the `knnmi` console script. It never exits the
//! process and never panics on bad input; it returns the exit code (0 success, 1 an output
//! file could not be written, 2 a usage or input error) and prints at most one line
//! `knnmi: error: …` to standard error.

use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use clap::error::ErrorKind;
use clap::{Args, Parser, Subcommand};

use crate::io::{load_table, Table, TableKind};
use crate::select::{select, SelectOptions, ThresholdMode, Thresholds};
use crate::{conditional_mutual_info, mutual_info, Algorithm, KnnmiError, Matrix, MiOptions};

const ABOUT: &str = "Exact, fast KSG k-nearest-neighbour mutual information and feature selection";

const LONG_ABOUT: &str = "\
Exact, fast KSG k-nearest-neighbour mutual information and feature selection.

knnmi estimates mutual information (in nats) with the Kraskov-Stoegbauer-Grassberger
estimators: for every sample it finds the k nearest neighbours in the joint space (max-norm,
the sample itself excluded) and counts the samples closer than that in each marginal space.
Algorithm 1 (default) uses the k-th neighbour distance in the joint space, algorithm 2 the
marginal extents of the k neighbours. Columns are standardised first unless --no-normalize;
a constant column gives 0. Tied values (discrete columns such as foot contacts) take Gao et
al.'s rule under algorithm 1; algorithm 2 has none and refuses a variable with more than
N/1000 rows each equal to more than k other rows.

Inputs: CSV with a header row, .npy (1-D or 2-D), .npz (every 1-D array is a column, every
2-D array `a` gives columns a[0], a[1], ...) and the replay .npz of htssac runs (columns: the
observation channels by name, then `reward` and `episode`).

Column lists (COLS): comma-separated names or 0-based indices, ranges a:b (half-open, like
Python), or * for all. `knnmi columns FILE` shows what a file holds.";

const SELECT_LONG_ABOUT: &str = "\
Select channels and history lengths with the four conditions of HTS-SAC.

For state channels X_i, the target R (reward) and episode ids:
  (a) relevance    I(X_i; R); a key channel needs >= theta_a.
  (b) change rate  I({X_ref, X_j}; R) - I(X_ref; R) with ref the most relevant channel;
                   a key channel needs > theta_b.
  (c) delay MI     D_i(d) = I(X_i at t-d; R at t) for d = 0..max-delay, never across an
                   episode boundary; history length L_i = 1 + the largest d with
                   D_i(d) >= theta_c (at least 1).
  (d) redundancy   I(X_i; X_j); of a pair with >= theta_d the less relevant is dropped.

Thresholds are given (--theta-a/-b/-c/-d, each with the library's default) or found by
--auto: permutation tests with block-shuffled rewards, corrected for the many tests with the
max statistic at family-wise level --alpha, so that pure-noise channels get no history.

Prints one row per channel (relevance, change rate, peak delay MI and its lag, history
length L, decision) and a summary; --json OUT writes the selection as JSON (- for stdout).";

/// The parsed command line.
#[derive(Parser, Debug)]
#[command(
    name = "knnmi",
    version,
    about = ABOUT,
    long_about = LONG_ABOUT,
    propagate_version = true,
    arg_required_else_help = true
)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Estimate I(X;Y), or I(X;Y|Z) with --z, between column sets of a table.
    #[command(
        long_about = "Estimate I(X;Y) in nats between two sets of columns of a table, or the \
                      conditional I(X;Y|Z) with --z (the KSG form of Frenzel and Pompe, \
                      algorithm 1).\n\nExample: knnmi mi data.csv --x a,b --y c --k 5"
    )]
    Mi(MiArgs),
    /// Select channels and history lengths (relevance, change rate, delay MI, redundancy).
    #[command(long_about = SELECT_LONG_ABOUT)]
    Select(SelectArgs),
    /// List the columns of a table (index, name, number of rows).
    Columns(ColumnsArgs),
}

/// Estimator options shared by `mi` and `select`.
#[derive(Args, Debug, Clone)]
pub struct EstimatorArgs {
    /// Number of nearest neighbours (larger: less variance, more bias).
    #[arg(long, default_value_t = 3, value_parser = positive)]
    pub k: usize,
    /// KSG algorithm: 1 (k-th joint neighbour distance) or 2 (marginal neighbour extents).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    pub algorithm: u32,
    /// Use the columns as they are instead of standardising each (mean 0, std 1).
    #[arg(long)]
    pub no_normalize: bool,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = positive)]
    pub threads: Option<usize>,
}

impl EstimatorArgs {
    fn options(&self) -> Result<MiOptions, Failure> {
        Ok(MiOptions {
            k: self.k,
            algorithm: Algorithm::from_number(self.algorithm).map_err(Failure::Input)?,
            normalize: !self.no_normalize,
            threads: self.threads,
        })
    }
}

/// Arguments of `knnmi mi`.
#[derive(Args, Debug)]
pub struct MiArgs {
    /// Input table (.csv, .npy or .npz).
    pub file: PathBuf,
    /// Columns of X (names, indices, ranges a:b, or *).
    #[arg(long, value_name = "COLS")]
    pub x: String,
    /// Columns of Y.
    #[arg(long, value_name = "COLS")]
    pub y: String,
    /// Columns of Z: estimate the conditional I(X;Y|Z) (algorithm 1 only).
    #[arg(long, value_name = "COLS")]
    pub z: Option<String>,
    #[command(flatten)]
    pub estimator: EstimatorArgs,
    /// Print one JSON object instead of the text line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `knnmi select`.
#[derive(Args, Debug)]
pub struct SelectArgs {
    /// Input table (.csv, .npy or .npz; a replay .npz needs no --target/--episode).
    pub file: PathBuf,
    /// Target column R, the reward (default "reward" for a replay .npz).
    #[arg(long, value_name = "COL")]
    pub target: Option<String>,
    /// Episode id column; delayed pairs never cross episodes (default "episode" for a
    /// replay .npz; otherwise one episode).
    #[arg(long, value_name = "COL")]
    pub episode: Option<String>,
    /// Channel columns (default: all but the target and episode columns).
    #[arg(long, value_name = "COLS")]
    pub channels: Option<String>,
    /// Largest delay d of the time-delay MI D_i(d).
    #[arg(long, default_value_t = 10)]
    pub max_delay: usize,
    #[command(flatten)]
    pub estimator: EstimatorArgs,
    /// (a) relevance threshold theta_a (nats).
    #[arg(
        long,
        value_name = "A",
        allow_negative_numbers = true,
        conflicts_with = "auto",
        default_value_t = Thresholds::default().theta_a
    )]
    pub theta_a: f64,
    /// (b) change-rate threshold theta_b (nats).
    #[arg(
        long,
        value_name = "B",
        allow_negative_numbers = true,
        conflicts_with = "auto",
        default_value_t = Thresholds::default().theta_b
    )]
    pub theta_b: f64,
    /// (c) delay-MI threshold theta_c (nats; the paper uses 0.3).
    #[arg(
        long,
        value_name = "C",
        allow_negative_numbers = true,
        conflicts_with = "auto",
        default_value_t = Thresholds::default().theta_c
    )]
    pub theta_c: f64,
    /// (d) redundancy threshold theta_d (nats; also used with --auto).
    #[arg(
        long,
        value_name = "D",
        allow_negative_numbers = true,
        default_value_t = Thresholds::default().theta_d
    )]
    pub theta_d: f64,
    /// Find theta_a, theta_b, theta_c by permutation tests (max-statistic corrected).
    #[arg(long)]
    pub auto: bool,
    /// Family-wise error level of --auto.
    #[arg(long, default_value_t = 0.05, requires = "auto")]
    pub alpha: f64,
    /// Number of permutations of --auto.
    #[arg(long, default_value_t = 100, requires = "auto",
          value_parser = positive)]
    pub permutations: usize,
    /// Seed of the --auto shuffles.
    #[arg(long, default_value_t = 0, requires = "auto")]
    pub seed: u64,
    /// Reward block length of the --auto shuffles (default 2 * (max-delay + 1)).
    #[arg(long, requires = "auto", value_parser = positive)]
    pub block_length: Option<usize>,
    /// History tiers, e.g. 10,5,1: every history length is rounded up to a tier (one
    /// beyond the last tier is cut to it).
    #[arg(long, value_delimiter = ',', value_name = "LENGTHS")]
    pub tiers: Option<Vec<usize>>,
    /// Write the selection as JSON to OUT (atomically; "-" prints it instead of the table).
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
}

/// Arguments of `knnmi columns`.
#[derive(Args, Debug)]
pub struct ColumnsArgs {
    /// Input table (.csv, .npy or .npz).
    pub file: PathBuf,
}

/// Why a command failed.
#[derive(Debug)]
enum Failure {
    /// Bad options or input data: exit 2.
    Usage(String),
    /// A library error about the input: exit 2.
    Input(KnnmiError),
    /// An output could not be written: exit 1.
    Output(String),
}

impl Failure {
    fn usage(msg: impl Into<String>) -> Failure {
        Failure::Usage(msg.into())
    }

    fn code(&self) -> i32 {
        match self {
            Failure::Usage(_) | Failure::Input(_) => 2,
            Failure::Output(_) => 1,
        }
    }

    fn message(&self) -> String {
        match self {
            Failure::Usage(m) | Failure::Output(m) => m.clone(),
            Failure::Input(e) => e.to_string(),
        }
    }
}

impl From<KnnmiError> for Failure {
    fn from(e: KnnmiError) -> Self {
        Failure::Input(e)
    }
}

/// Runs the `knnmi` command line on `args` (the first item is the program name) and
/// returns the exit code: 0 on success (also for `--help` and `--version`), 2 for a usage
/// or input error, 1 when an output file cannot be written. Results go to standard output;
/// a failure prints one line `knnmi: error: …` to standard error.
pub fn run<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let args: Vec<OsString> = args.into_iter().map(Into::into).collect();
    let outcome = std::panic::catch_unwind(move || run_inner(args));
    match outcome {
        Ok(code) => code,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            error_line(&format!("internal error: {what}"));
            70
        }
    }
}

fn run_inner(args: Vec<OsString>) -> i32 {
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return clap_failure(&e),
    };
    let result = match &cli.command {
        Command::Mi(a) => cmd_mi(a),
        Command::Select(a) => cmd_select(a),
        Command::Columns(a) => cmd_columns(a),
    };
    match result {
        Ok(text) => {
            let mut out = std::io::stdout().lock();
            // A closed pipe (`knnmi ... | head`) is not an error worth reporting.
            let _ = out.write_all(text.as_bytes());
            let _ = out.flush();
            0
        }
        Err(f) => {
            error_line(&f.message());
            f.code()
        }
    }
}

/// Prints `knnmi: error: MSG` as one line on standard error.
fn error_line(msg: &str) {
    let one_line = msg.split_whitespace().collect::<Vec<_>>().join(" ");
    // One write, so that the line stays whole when other threads print too.
    let line = format!("knnmi: error: {one_line}\n");
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// Help and version go to standard output with exit 0; every other clap error becomes one
/// line on standard error with exit 2.
fn clap_failure(e: &clap::Error) -> i32 {
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = e.print();
            0
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            error_line("no command given (commands: mi, select, columns; try 'knnmi --help')");
            2
        }
        _ => {
            // The rendered error is paragraphs: the message (possibly over several lines,
            // e.g. the list of missing arguments), tips, usage, and a pointer to --help.
            let rendered = e.render().to_string();
            let mut msg = String::new();
            for (i, para) in rendered.split("\n\n").enumerate() {
                let text = para.split_whitespace().collect::<Vec<_>>().join(" ");
                if i == 0 {
                    msg = text.trim_start_matches("error:").trim().to_string();
                } else if text.starts_with("tip:") {
                    let _ = write!(msg, " ({text})");
                }
            }
            if msg.is_empty() {
                msg = "invalid arguments".into();
            }
            msg.push_str("; try 'knnmi --help'");
            error_line(&msg);
            2
        }
    }
}

/// Parses a whole number ≥ 1 (for --k, --threads, --permutations, --block-length).
fn positive(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(v) => Ok(v),
        Err(_) => Err(format!("'{s}' is not a whole number ≥ 1")),
    }
}

fn load(path: &Path) -> Result<Table, Failure> {
    load_table(path).map_err(Failure::Input)
}

/// Resolves a column list, turning an unknown name into a message that lists valid ones.
fn columns(table: &Table, spec: &str, flag: &str, path: &Path) -> Result<Vec<usize>, Failure> {
    table
        .resolve_columns(spec)
        .map_err(|e| describe(e, table, flag, path))
}

/// Resolves exactly one column.
fn one_column(table: &Table, spec: &str, flag: &str, path: &Path) -> Result<usize, Failure> {
    let idx = if table.names.iter().any(|n| n == spec) {
        table
            .column_by_name(spec)
            .map_err(|e| describe(e, table, flag, path))?
    } else {
        let cols = columns(table, spec, flag, path)?;
        match cols.as_slice() {
            [one] => *one,
            _ => {
                return Err(Failure::usage(format!(
                    "{flag} takes one column, '{spec}' gives {}",
                    cols.len()
                )))
            }
        }
    };
    Ok(idx)
}

fn describe(e: KnnmiError, table: &Table, flag: &str, path: &Path) -> Failure {
    match e {
        KnnmiError::UnknownChannel(name) => Failure::Usage(format!(
            "{flag}: unknown column '{name}' in {} (valid columns: {})",
            path.display(),
            table.few_names()
        )),
        KnnmiError::Input(m) => Failure::Usage(format!("{flag}: {m}")),
        other => Failure::Input(other),
    }
}

fn matrix(table: &Table, idx: &[usize]) -> Result<Matrix, Failure> {
    Matrix::from_columns(table.columns_of(idx)).map_err(Failure::Input)
}

fn cmd_mi(a: &MiArgs) -> Result<String, Failure> {
    let opts = a.estimator.options()?;
    if a.z.is_some() && opts.algorithm != Algorithm::Ksg1 {
        return Err(Failure::usage(
            "conditional MI (--z) is available with --algorithm 1 only",
        ));
    }
    let table = load(&a.file)?;
    if table.nrows() == 0 {
        return Err(Failure::usage(format!(
            "{}: the table has no rows",
            a.file.display()
        )));
    }
    let xi = columns(&table, &a.x, "--x", &a.file)?;
    let yi = columns(&table, &a.y, "--y", &a.file)?;
    let zi = match &a.z {
        Some(spec) => Some(columns(&table, spec, "--z", &a.file)?),
        None => None,
    };
    let (xm, ym) = (matrix(&table, &xi)?, matrix(&table, &yi)?);
    let mi = match &zi {
        Some(zi) => conditional_mutual_info(&xm, &ym, &matrix(&table, zi)?, &opts)?,
        None => mutual_info(&xm, &ym, &opts)?,
    };
    let n = table.nrows();
    if a.json {
        let value = serde_json::json!({
            "mi": finite_or_null(mi),
            "x": table.names_of(&xi),
            "y": table.names_of(&yi),
            "z": zi.as_ref().map(|z| table.names_of(z)),
            "k": opts.k,
            "algorithm": opts.algorithm.number(),
            "normalize": opts.normalize,
            "n": n,
        });
        return Ok(format!("{value}\n"));
    }
    let lhs = if zi.is_some() { "I(X;Y|Z)" } else { "I(X;Y)" };
    let norm = if opts.normalize {
        ""
    } else {
        ", not normalised"
    };
    Ok(format!(
        "{lhs} = {mi:.6} nats (KSG-{}, k={}, N={n}{norm})\n",
        opts.algorithm.number(),
        opts.k
    ))
}

fn finite_or_null(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

impl SelectArgs {
    /// Refuses bad option values before the table is read.
    fn check(&self) -> Result<(), Failure> {
        if let Some(out) = self.json_file() {
            // the selection written over its own input would lose the data
            let same = |p: &Path| std::fs::canonicalize(p).ok();
            if same(out).is_some() && same(out) == same(&self.file) {
                return Err(Failure::Usage(format!(
                    "--json {} is the input file; write the selection elsewhere",
                    out.display()
                )));
            }
        }
        for (name, v) in [
            ("theta-a", self.theta_a),
            ("theta-b", self.theta_b),
            ("theta-c", self.theta_c),
            ("theta-d", self.theta_d),
        ] {
            if !v.is_finite() {
                return Err(Failure::usage(format!(
                    "--{name} must be a finite number, got {v}"
                )));
            }
        }
        if self.auto && !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(Failure::usage(format!(
                "--alpha must lie strictly between 0 and 1, got {}",
                self.alpha
            )));
        }
        Ok(())
    }

    /// The library's options: given thresholds or --auto, tiers sorted and deduplicated.
    fn options(&self, mi: MiOptions) -> SelectOptions {
        let mode = if self.auto {
            ThresholdMode::Auto {
                alpha: self.alpha,
                permutations: self.permutations,
                seed: self.seed,
                theta_d: self.theta_d,
            }
        } else {
            ThresholdMode::Manual(Thresholds {
                theta_a: self.theta_a,
                theta_b: self.theta_b,
                theta_c: self.theta_c,
                theta_d: self.theta_d,
            })
        };
        let tiers = self.tiers.as_ref().map(|t| {
            let mut t = t.clone();
            t.sort_unstable();
            t.dedup();
            t
        });
        SelectOptions {
            max_delay: self.max_delay,
            mode,
            mi,
            block_length: self.block_length,
            tiers,
        }
    }

    /// The JSON output file, unless there is none or it is standard output ("-").
    fn json_file(&self) -> Option<&Path> {
        self.json.as_deref().filter(|p| *p != Path::new("-"))
    }
}

/// The columns of the table that `knnmi select` uses.
struct SelectColumns {
    target: usize,
    episode: Option<usize>,
    channels: Vec<usize>,
}

/// Resolves --target, --episode and --channels (with the replay .npz defaults).
fn select_columns(table: &Table, a: &SelectArgs) -> Result<SelectColumns, Failure> {
    let replay = table.kind == TableKind::ReplayNpz;
    let target_spec = match (&a.target, replay) {
        (Some(t), _) => t.clone(),
        (None, true) => "reward".to_string(),
        (None, false) => {
            return Err(Failure::usage(format!(
                "--target COL is required for a {} file (columns: {})",
                table.kind.describe(),
                table.few_names()
            )))
        }
    };
    let target = one_column(table, &target_spec, "--target", &a.file)?;
    let episode_spec = match (&a.episode, replay) {
        (Some(e), _) => Some(e.clone()),
        (None, true) if table.names.iter().any(|n| n == "episode") => Some("episode".into()),
        _ => None,
    };
    let episode = match &episode_spec {
        Some(spec) => Some(one_column(table, spec, "--episode", &a.file)?),
        None => None,
    };
    if episode == Some(target) {
        return Err(Failure::usage(
            "--episode and --target name the same column",
        ));
    }
    let channels: Vec<usize> = match &a.channels {
        Some(spec) => {
            let c = columns(table, spec, "--channels", &a.file)?;
            for (col, flag) in [(Some(target), "target"), (episode, "episode")] {
                if let Some(col) = col.filter(|col| c.contains(col)) {
                    return Err(Failure::usage(format!(
                        "--channels includes the {flag} column '{}'",
                        table.names[col]
                    )));
                }
            }
            c
        }
        None => (0..table.ncols())
            .filter(|&j| j != target && Some(j) != episode)
            .collect(),
    };
    if channels.is_empty() {
        return Err(Failure::usage(format!(
            "no channel columns left in {} besides the target",
            a.file.display()
        )));
    }
    Ok(SelectColumns {
        target,
        episode,
        channels,
    })
}

fn cmd_select(a: &SelectArgs) -> Result<String, Failure> {
    let mi = a.estimator.options()?;
    a.check()?;
    let table = load(&a.file)?;
    if let Some(out) = a.json_file() {
        // a folder that is not there is refused before the estimates, not after them
        let folder = out.parent().filter(|d| !d.as_os_str().is_empty());
        if let Some(dir) = folder.filter(|d| !d.is_dir()) {
            return Err(Failure::Output(format!(
                "--json {}: {} is not a folder",
                out.display(),
                dir.display()
            )));
        }
    }
    let cols = select_columns(&table, a)?;
    let x = matrix(&table, &cols.channels)?;
    let episode = match cols.episode {
        Some(c) => Some(table.integer_column(c).map_err(Failure::Input)?),
        None => None,
    };
    let names = table.names_of(&cols.channels);
    let r = &table.columns[cols.target];
    let sel = select(&x, r, Some(names), episode.as_deref(), &a.options(mi))?;

    if a.json.as_deref() == Some(Path::new("-")) {
        let mut s = sel.to_json();
        if !s.ends_with('\n') {
            s.push('\n');
        }
        return Ok(s);
    }
    if let Some(out) = a.json_file() {
        write_atomically(out, &sel.to_json())?;
    }
    let episodes = match (cols.episode, &episode) {
        (Some(c), Some(e)) => format!("{} episodes (column '{}')", count_runs(e), table.names[c]),
        _ => "one episode".to_string(),
    };
    let mut text = format!(
        "{}: N={}, {} channels, target '{}', {episodes}, max delay {}, k={}, KSG-{}\n\n",
        a.file.display(),
        table.nrows(),
        sel.channel_names.len(),
        table.names[cols.target],
        sel.max_delay,
        sel.k,
        sel.algorithm.number()
    );
    text.push_str(&sel.render());
    if let Some(out) = a.json_file() {
        let _ = writeln!(text, "selection written to {}", out.display());
    }
    Ok(text)
}

/// The number of episodes: runs of equal consecutive ids.
fn count_runs(ids: &[i64]) -> usize {
    if ids.is_empty() {
        return 0;
    }
    1 + ids.windows(2).filter(|w| w[0] != w[1]).count()
}

/// Writes `text` to a temporary file beside `path`, then renames it into place.
fn write_atomically(path: &Path, text: &str) -> Result<(), Failure> {
    let fail = |what: &str, e: std::io::Error| {
        Failure::Output(format!("cannot {what} {}: {e}", path.display()))
    };
    let file_name = path.file_name().ok_or_else(|| {
        Failure::Output(format!("--json: '{}' is not a file name", path.display()))
    })?;
    let mut tmp_name = OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        if !text.ends_with('\n') {
            f.write_all(b"\n")?;
        }
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(fail("write", e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail("write", e)
    })
}

fn cmd_columns(a: &ColumnsArgs) -> Result<String, Failure> {
    let table = load(&a.file)?;
    let n = table.nrows();
    let mut text = format!(
        "{}: {}, {} columns, N={n}\n",
        a.file.display(),
        table.kind.describe(),
        table.ncols()
    );
    let iw = table.ncols().saturating_sub(1).to_string().len().max(5);
    let nw = table
        .names
        .iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(0)
        .max(4);
    let _ = writeln!(text, "{:>iw$}  {:<nw$}  N", "index", "name");
    for (i, name) in table.names.iter().enumerate() {
        let pad = nw.saturating_sub(name.chars().count());
        let _ = writeln!(
            text,
            "{i:>iw$}  {name}{}  {}",
            " ".repeat(pad),
            table.columns[i].len()
        );
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn clap_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn usage_errors_exit_two() {
        assert_eq!(run(["knnmi"]), 2);
        assert_eq!(run(["knnmi", "frobnicate"]), 2);
        assert_eq!(run(["knnmi", "mi", "x.csv", "--x", "a"]), 2);
        assert_eq!(
            run(["knnmi", "mi", "x.csv", "--x", "a", "--y", "b", "--k", "0"]),
            2
        );
        assert_eq!(
            run(["knnmi", "select", "x.csv", "--auto", "--theta-a", "1"]),
            2
        );
        assert_eq!(run(["knnmi", "select", "x.csv", "--alpha", "0.1"]), 2);
        assert_eq!(run(["knnmi", "columns", "/nonexistent/file.csv"]), 2);
        assert_eq!(run(["knnmi", "columns", "file.xyz"]), 2);
    }

    #[test]
    fn episode_runs_are_counted() {
        assert_eq!(count_runs(&[]), 0);
        assert_eq!(count_runs(&[0, 0, 1, 1, 1, 2]), 3);
    }
}
