//! Integration tests of the `knnmi` command line: real files (CSV, .npy, .npz, replay .npz)
//! written by small writers in this file, the binary run as a process.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A temporary file that is removed when dropped.
struct TempFile(PathBuf);

impl TempFile {
    fn new(name: &str) -> TempFile {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        TempFile(
            std::env::temp_dir().join(format!("knnmi-cli-test-{}-{n}-{name}", std::process::id())),
        )
    }

    fn with(name: &str, bytes: &[u8]) -> TempFile {
        let t = TempFile::new(name);
        std::fs::write(&t.0, bytes).unwrap();
        t
    }

    fn path(&self) -> &Path {
        &self.0
    }

    fn arg(&self) -> &str {
        self.0.to_str().unwrap()
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn knnmi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_knnmi"))
        .args(args)
        .output()
        .expect("run knnmi")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs knnmi and expects success; returns stdout.
fn ok(args: &[&str]) -> String {
    let o = knnmi(args);
    assert_eq!(
        o.status.code(),
        Some(0),
        "knnmi {args:?} failed:\n{}{}",
        stdout(&o),
        stderr(&o)
    );
    stdout(&o)
}

/// Runs knnmi and expects exit `code` with exactly one `knnmi: error:` line on stderr;
/// returns that line.
fn fails(code: i32, args: &[&str]) -> String {
    let o = knnmi(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "knnmi {args:?}: {err}");
    assert_eq!(
        err.lines().count(),
        1,
        "knnmi {args:?}: not one line: {err:?}"
    );
    assert!(err.starts_with("knnmi: error: "), "{err:?}");
    assert!(!err.contains("panicked"), "{err:?}");
    assert!(o.stdout.is_empty(), "stdout not empty: {}", stdout(&o));
    err
}

// ---------------------------------------------------------------------------------------
// Data and writers

/// A small deterministic generator of standard normal numbers (xorshift + Box-Muller).
struct Gauss(u64);

impl Gauss {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Columns x, y (correlation `rho`) and an independent z, N rows.
fn gaussian_pair(n: usize, rho: f64, seed: u64) -> Vec<Vec<f64>> {
    let mut g = Gauss(seed);
    let mut cols: Vec<Vec<f64>> = (0..3).map(|_| Vec::with_capacity(n)).collect();
    for _ in 0..n {
        let x = g.normal();
        let y = rho * x + (1.0 - rho * rho).sqrt() * g.normal();
        cols[0].push(x);
        cols[1].push(y);
        cols[2].push(g.normal());
    }
    cols
}

fn csv_text(names: &[&str], cols: &[Vec<f64>]) -> String {
    let mut s = names.join(",");
    s.push('\n');
    for i in 0..cols[0].len() {
        let row: Vec<String> = cols.iter().map(|c| format!("{}", c[i])).collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// A `.npy` file (format 1.0) with the given dtype, shape and raw little-endian data.
fn npy(descr: &str, fortran: bool, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape_s = if shape.len() == 1 {
        format!("({},)", shape[0])
    } else {
        let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        format!("({})", parts.join(", "))
    };
    let fortran = if fortran { "True" } else { "False" };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape_s}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// A 2-D `<f8` array from columns, in C or Fortran order.
fn npy_f8_2d(cols: &[Vec<f64>], fortran: bool) -> Vec<u8> {
    let (n, d) = (cols[0].len(), cols.len());
    let mut data = Vec::with_capacity(n * d * 8);
    if fortran {
        for c in cols {
            for v in c {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
    } else {
        for i in 0..n {
            for c in cols {
                data.extend_from_slice(&c[i].to_le_bytes());
            }
        }
    }
    npy("<f8", fortran, &[n, d], &data)
}

fn npy_f8_1d(v: &[f64]) -> Vec<u8> {
    let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    npy("<f8", false, &[v.len()], &data)
}

fn npy_i8_1d(v: &[i64]) -> Vec<u8> {
    let data: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    npy("<i8", false, &[v.len()], &data)
}

fn npy_bool_1d(v: &[bool]) -> Vec<u8> {
    let data: Vec<u8> = v.iter().map(|&b| b as u8).collect();
    npy("|b1", false, &[v.len()], &data)
}

/// A numpy unicode array `<U{width}` (UTF-32LE, NUL padded).
fn npy_unicode(names: &[&str]) -> Vec<u8> {
    let width = names
        .iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(1)
        .max(1);
    let mut data = Vec::new();
    for s in names {
        let mut chars: Vec<u32> = s.chars().map(u32::from).collect();
        chars.resize(width, 0);
        data.extend(chars.iter().flat_map(|c| c.to_le_bytes()));
    }
    npy(&format!("<U{width}"), false, &[names.len()], &data)
}

/// A numpy bytes array `|S{width}` (NUL padded).
fn npy_bytes(names: &[&str]) -> Vec<u8> {
    let width = names.iter().map(|s| s.len()).max().unwrap_or(1).max(1);
    let mut data = Vec::new();
    for s in names {
        let mut b = s.as_bytes().to_vec();
        b.resize(width, 0);
        data.extend(b);
    }
    npy(&format!("|S{width}"), false, &[names.len()], &data)
}

/// A `.npz` archive of the given members (key, .npy bytes).
fn npz(members: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = zip::ZipWriter::new(&mut buf);
        let method = if deflate {
            zip::CompressionMethod::Deflated
        } else {
            zip::CompressionMethod::Stored
        };
        let opts = zip::write::SimpleFileOptions::default().compression_method(method);
        for (key, bytes) in members {
            w.start_file(format!("{key}.npy"), opts).unwrap();
            w.write_all(bytes).unwrap();
        }
        w.finish().unwrap();
    }
    buf.into_inner()
}

const CHANNELS: [&str; 4] = ["base_x", "pitch_rate", "noise", "base_x_copy"];

/// A replay buffer: 4 channels (one drives the reward now, one with a delay of 2 steps,
/// one noise, one a noisy copy of the first), 4 episodes.
fn replay_npz(n: usize, bytes_names: bool, deflate: bool) -> Vec<u8> {
    let mut g = Gauss(7);
    let per = n / 4;
    let mut obs: Vec<Vec<f64>> = (0..4).map(|_| Vec::with_capacity(n)).collect();
    for _ in 0..n {
        let a = g.normal();
        obs[0].push(a);
        obs[1].push(g.normal());
        obs[2].push(g.normal());
        obs[3].push(a + 0.6 * g.normal());
    }
    let episode: Vec<i64> = (0..n).map(|i| (i / per) as i64).collect();
    let rew: Vec<f64> = (0..n)
        .map(|i| {
            let lagged = if i >= 2 && episode[i - 2] == episode[i] {
                obs[1][i - 2]
            } else {
                0.0
            };
            obs[0][i] + 0.9 * lagged + 0.1 * g.normal()
        })
        .collect();
    let terminated: Vec<bool> = (0..n).map(|i| (i + 1) % per == 0).collect();
    let act: Vec<Vec<f64>> = (0..12)
        .map(|_| (0..n).map(|_| g.normal()).collect())
        .collect();
    let names = if bytes_names {
        npy_bytes(&CHANNELS)
    } else {
        npy_unicode(&CHANNELS)
    };
    npz(
        &[
            ("obs", npy_f8_2d(&obs, false)),
            ("act", npy_f8_2d(&act, false)),
            ("rew", npy_f8_1d(&rew)),
            ("next_obs", npy_f8_2d(&obs, false)),
            ("terminated", npy_bool_1d(&terminated)),
            ("truncated", npy_bool_1d(&vec![false; n])),
            ("episode", npy_i8_1d(&episode)),
            ("channel_names", names),
        ],
        deflate,
    )
}

/// Parses the number of an `I(X;Y) = 0.123456 nats (...)` line.
fn mi_value(line: &str) -> f64 {
    let rest = line.split(" = ").nth(1).expect("an '=' in the output");
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

// ---------------------------------------------------------------------------------------
// Tests

#[test]
fn help_and_version_exit_zero_on_stdout() {
    let top = ok(&["--help"]);
    for word in ["mi", "select", "columns", "KSG"] {
        assert!(top.contains(word), "{word} missing from --help:\n{top}");
    }
    let mi = ok(&["mi", "--help"]);
    assert!(
        mi.contains("--algorithm") && mi.contains("--no-normalize"),
        "{mi}"
    );
    let sel = ok(&["select", "--help"]);
    for word in [
        "--theta-a",
        "--auto",
        "--alpha",
        "--max-delay",
        "--tiers",
        "relevance",
    ] {
        assert!(sel.contains(word), "{word} missing from select --help");
    }
    assert!(ok(&["--version"]).starts_with("knnmi "));
}

#[test]
fn columns_lists_names_indices_and_rows() {
    let cols = gaussian_pair(5, 0.5, 1);
    let f = TempFile::with("cols.csv", csv_text(&["a", "b", "c"], &cols).as_bytes());
    let out = ok(&["columns", f.arg()]);
    assert!(out.contains("3 columns, N=5"), "{out}");
    let rows: Vec<&str> = out.lines().skip(2).collect();
    assert_eq!(rows.len(), 3, "{out}");
    assert!(rows[1].split_whitespace().eq(["1", "b", "5"]), "{out}");
}

#[test]
fn mi_on_csv_matches_the_gaussian_closed_form() {
    let cols = gaussian_pair(3000, 0.8, 11);
    let f = TempFile::with("gauss.csv", csv_text(&["x", "y", "z"], &cols).as_bytes());
    let truth = -0.5 * (1.0f64 - 0.64).ln();
    let out = ok(&["mi", f.arg(), "--x", "x", "--y", "y"]);
    assert!(out.starts_with("I(X;Y) = "), "{out}");
    assert!(out.contains("KSG-1, k=3, N=3000"), "{out}");
    assert!((mi_value(&out) - truth).abs() < 0.05, "{out} vs {truth}");

    let out2 = ok(&[
        "mi",
        f.arg(),
        "--x",
        "0",
        "--y",
        "1",
        "--algorithm",
        "2",
        "--k",
        "5",
    ]);
    assert!(out2.contains("KSG-2, k=5"), "{out2}");
    assert!((mi_value(&out2) - truth).abs() < 0.05, "{out2} vs {truth}");

    let indep = ok(&["mi", f.arg(), "--x", "x", "--y", "z", "--threads", "1"]);
    assert!(mi_value(&indep).abs() < 0.05, "{indep}");
}

#[test]
fn mi_json_and_conditional() {
    let cols = gaussian_pair(1000, 0.6, 5);
    let f = TempFile::with("json.csv", csv_text(&["x", "y", "z"], &cols).as_bytes());
    let out = ok(&["mi", f.arg(), "--x", "x", "--y", "y,z", "--json"]);
    assert_eq!(out.lines().count(), 1, "{out}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["mi"].as_f64().unwrap() > 0.1, "{v}");
    assert_eq!(v["x"], serde_json::json!(["x"]));
    assert_eq!(v["y"], serde_json::json!(["y", "z"]));
    assert!(v["z"].is_null());
    assert_eq!(v["k"], 3);
    assert_eq!(v["algorithm"], 1);
    assert_eq!(v["n"], 1000);

    // z is independent of both: I(X;Y|Z) is close to I(X;Y).
    let plain = mi_value(&ok(&["mi", f.arg(), "--x", "x", "--y", "y"]));
    let cond = ok(&["mi", f.arg(), "--x", "x", "--y", "y", "--z", "z"]);
    assert!(cond.starts_with("I(X;Y|Z) = "), "{cond}");
    assert!((mi_value(&cond) - plain).abs() < 0.06, "{cond} vs {plain}");
    let v: serde_json::Value = serde_json::from_str(&ok(&[
        "mi",
        f.arg(),
        "--x",
        "x",
        "--y",
        "y",
        "--z",
        "2",
        "--json",
    ]))
    .unwrap();
    assert_eq!(v["z"], serde_json::json!(["z"]));
}

#[test]
fn npy_c_and_fortran_order_give_the_same_estimate() {
    let cols = gaussian_pair(800, 0.7, 3);
    let c = TempFile::with("c.npy", &npy_f8_2d(&cols, false));
    let f = TempFile::with("f.npy", &npy_f8_2d(&cols, true));
    let a = ok(&["mi", c.arg(), "--x", "0", "--y", "1"]);
    let b = ok(&["mi", f.arg(), "--x", "0", "--y", "1"]);
    assert_eq!(a, b);
    let listed = ok(&["columns", c.arg()]);
    assert!(listed.contains(".npy, 3 columns, N=800"), "{listed}");
    // A 1-D array is one column "0".
    let one = TempFile::with("one.npy", &npy_f8_1d(&cols[0]));
    assert!(ok(&["columns", one.arg()]).contains("1 columns, N=800"));
}

/// A 2-D array written by npyz's writer, in Fortran order with the given dtype.
fn npyz_2d<T: npyz::Serialize>(descr: &str, cols: &[Vec<T>]) -> Vec<u8> {
    use npyz::WriterBuilder;
    let (n, d) = (cols[0].len() as u64, cols.len() as u64);
    let mut buf = Vec::new();
    let mut w = npyz::WriteOptions::new()
        .dtype(npyz::DType::Plain(descr.parse().unwrap()))
        .shape(&[n, d])
        .order(npyz::Order::Fortran)
        .writer(&mut buf)
        .begin_nd()
        .unwrap();
    for c in cols {
        w.extend(c).unwrap();
    }
    w.finish().unwrap();
    buf
}

#[test]
fn npy_float_widths_and_byte_orders_give_the_same_estimate() {
    use npyz::half::f16;
    // Values exact in float16, so that every width holds the same numbers.
    let cols: Vec<Vec<f64>> = gaussian_pair(600, 0.8, 5)
        .into_iter()
        .map(|c| c.iter().map(|&v| f16::from_f64(v).to_f64()).collect())
        .collect();
    let f8 = TempFile::with("w8.npy", &npy_f8_2d(&cols, false));
    let as_f32: Vec<Vec<f32>> = cols
        .iter()
        .map(|c| c.iter().map(|&v| v as f32).collect())
        .collect();
    let as_f16: Vec<Vec<f16>> = cols
        .iter()
        .map(|c| c.iter().map(|&v| f16::from_f64(v)).collect())
        .collect();
    let f4 = TempFile::with("w4.npy", &npyz_2d(">f4", &as_f32));
    let f2 = TempFile::with("w2.npy", &npyz_2d("<f2", &as_f16));
    let want = ok(&["mi", f8.arg(), "--x", "0", "--y", "1"]);
    assert_eq!(ok(&["mi", f4.arg(), "--x", "0", "--y", "1"]), want);
    assert_eq!(ok(&["mi", f2.arg(), "--x", "0", "--y", "1"]), want);
}

#[test]
fn npy_header_problems_give_one_line_and_exit_two() {
    let raw = |header: &str, data: &[u8]| {
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "rec.npy",
            raw(
                "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,)}\n",
                &[0; 8],
            ),
            "structured",
        ),
        (
            "cplx.npy",
            npy("<c16", false, &[1], &[0; 16]),
            "unsupported .npy dtype '<c16'",
        ),
        (
            "huge.npy",
            npy("<f8", false, &[1 << 40, 1 << 40], &[]),
            "too large",
        ),
        (
            "long.npy",
            npy("<f8", false, &[1 << 40], &[0; 8]),
            "truncated",
        ),
        (
            "nodict.npy",
            raw(
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,)\n",
                &[0; 8],
            ),
            "malformed .npy header",
        ),
        (
            "v9.npy",
            b"\x93NUMPY\x09\x00\x00\x00".to_vec(),
            "unsupported .npy format version 9.0",
        ),
        (
            "wide.npz",
            npz(&[("m", npy("<f8", false, &[0, 1 << 40], &[]))], false),
            "no rows",
        ),
    ];
    for (name, bytes, what) in cases {
        let f = TempFile::with(name, &bytes);
        let err = fails(2, &["columns", f.arg()]);
        assert!(err.contains(what), "{name}: {err}");
    }
}

#[test]
fn generic_npz_names_columns_by_key() {
    let cols = gaussian_pair(300, 0.9, 9);
    let f = TempFile::with(
        "gen.npz",
        &npz(
            &[
                ("a", npy_f8_1d(&cols[0])),
                ("m", npy_f8_2d(&cols[1..], false)),
            ],
            true,
        ),
    );
    let out = ok(&["columns", f.arg()]);
    for name in ["a", "m[0]", "m[1]"] {
        assert!(out.contains(name), "{name} missing:\n{out}");
    }
    let v = mi_value(&ok(&["mi", f.arg(), "--x", "a", "--y", "m[0]"]));
    assert!(v > 0.5, "{v}");
}

#[test]
fn select_on_a_replay_npz_writes_the_json() {
    let f = TempFile::with("replay.npz", &replay_npz(1200, false, true));
    let listed = ok(&["columns", f.arg()]);
    assert!(
        listed.contains("replay .npz, 6 columns, N=1200"),
        "{listed}"
    );
    assert!(
        listed.contains("reward") && listed.contains("episode"),
        "{listed}"
    );

    let out_json = TempFile::new("selection.json");
    let out = ok(&[
        "select",
        f.arg(),
        "--max-delay",
        "3",
        "--theta-c",
        "0.15",
        "--theta-d",
        "0.5",
        "--json",
        out_json.arg(),
    ]);
    assert!(
        out.contains("target 'reward'") && out.contains("4 episodes"),
        "{out}"
    );
    let header = out.lines().find(|l| l.starts_with("channel")).unwrap();
    for col in [
        "relevance",
        "change rate",
        "peak delay MI",
        "lag",
        "L",
        "decision",
    ] {
        assert!(header.contains(col), "{col} missing: {header}");
    }
    let row = |name: &str| {
        out.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no row for {name}:\n{out}"))
            .to_string()
    };
    assert!(row("base_x").ends_with("key"), "{out}");
    assert!(
        row("base_x_copy").contains("dropped (redundant with base_x)"),
        "{out}"
    );
    // The delayed channel peaks at lag 2 and keeps 3 steps of history.
    let pitch: Vec<String> = row("pitch_rate")
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(pitch[4], "2", "{out}");
    assert_eq!(pitch[5], "3", "{out}");
    assert!(out.contains("reference channel: base_x"), "{out}");
    assert!(out.contains("kept 3 of 4 channels"), "{out}");

    let text = std::fs::read_to_string(out_json.path()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["history_lengths"]["base_x_copy"], 0);
    assert_eq!(v["history_lengths"]["pitch_rate"], 3);
    assert_eq!(v["reference"], "base_x");
    // No temporary file is left beside the output.
    let dir = out_json.path().parent().unwrap();
    let stem = out_json
        .path()
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    let leftovers = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&format!(".{stem}.tmp"))
        })
        .count();
    assert_eq!(leftovers, 0);

    // "--json -" prints the same selection to stdout.
    let printed = ok(&[
        "select",
        f.arg(),
        "--max-delay",
        "3",
        "--theta-c",
        "0.15",
        "--theta-d",
        "0.5",
        "--json",
        "-",
    ]);
    let w: serde_json::Value = serde_json::from_str(&printed).unwrap();
    assert_eq!(w["history_lengths"], v["history_lengths"]);
}

#[test]
fn select_on_a_stored_npz_with_bytes_names() {
    // The same replay as a stored (not deflated) .npz with |S names, and as a CSV.
    let f = TempFile::with("replay_s.npz", &replay_npz(600, true, false));
    let listed = ok(&["columns", f.arg()]);
    assert!(listed.contains("base_x_copy"), "{listed}");
    let a = ok(&[
        "select",
        f.arg(),
        "--max-delay",
        "2",
        "--channels",
        "base_x,pitch_rate",
    ]);
    assert!(a.contains("2 channels"), "{a}");
    assert!(!a.contains("noise"), "{a}");
    // Channels as an index range; tiers in any order.
    let table_out = ok(&[
        "select",
        f.arg(),
        "--max-delay",
        "2",
        "--channels",
        "0:2",
        "--tiers",
        "5,1",
    ]);
    assert!(table_out.contains("2 channels"), "{table_out}");
}

#[test]
fn select_auto_thresholds_run() {
    let f = TempFile::with("auto.npz", &replay_npz(400, false, true));
    let out = ok(&[
        "select",
        f.arg(),
        "--max-delay",
        "2",
        "--auto",
        "--alpha",
        "0.1",
        "--permutations",
        "19",
        "--seed",
        "3",
        "--threads",
        "2",
    ]);
    assert!(out.contains("thresholds (auto"), "{out}");
    let header = out.lines().find(|l| l.starts_with("channel")).unwrap();
    assert!(
        header.contains("p(a)") && header.contains("p(c)"),
        "{header}"
    );
    assert!(
        out.lines()
            .any(|l| l.starts_with("base_x ") && l.ends_with("key")),
        "{out}"
    );
    let noise = out.lines().find(|l| l.starts_with("noise ")).unwrap();
    assert!(!noise.ends_with("key"), "{out}");
}

#[test]
fn select_on_csv_needs_a_target() {
    let mut cols = gaussian_pair(200, 0.8, 2);
    cols.push((0..200).map(|i| (i / 50) as f64).collect());
    let f = TempFile::with(
        "sel.csv",
        csv_text(&["x", "r", "z", "ep"], &cols).as_bytes(),
    );
    let err = fails(2, &["select", f.arg()]);
    assert!(err.contains("--target"), "{err}");
    let out = ok(&[
        "select",
        f.arg(),
        "--target",
        "r",
        "--episode",
        "ep",
        "--max-delay",
        "2",
    ]);
    assert!(out.contains("4 episodes (column 'ep')"), "{out}");
    assert!(out.contains("2 channels"), "{out}");
    // ep, read as a channel, repeats each value 50 times: algorithm 2 refuses it by name
    let err = fails(
        2,
        &[
            "select",
            f.arg(),
            "--target",
            "r",
            "--channels",
            "x,ep",
            "--max-delay",
            "2",
            "--algorithm",
            "2",
        ],
    );
    assert!(
        err.contains("channel \"ep\"") && err.contains("algorithm 1"),
        "{err}"
    );
    let err = fails(
        2,
        &["select", f.arg(), "--target", "r", "--channels", "x,r"],
    );
    assert!(err.contains("target"), "{err}");
    // A fractional episode id is refused.
    let err = fails(2, &["select", f.arg(), "--target", "r", "--episode", "x"]);
    assert!(err.contains("integer"), "{err}");
}

#[test]
fn bad_files_give_one_line_and_exit_two() {
    let err = fails(2, &["columns", "/nonexistent/dir/data.csv"]);
    assert!(err.contains("cannot read"), "{err}");

    let txt = TempFile::with("data.xyz", b"1,2\n");
    let err = fails(2, &["columns", txt.arg()]);
    assert!(
        err.contains("unsupported file type '.xyz' (expected .csv, .npy or .npz)"),
        "{err}"
    );

    let bad = TempFile::with("bad.csv", b"a,b\n1,2\n3,oops\n");
    let err = fails(2, &["mi", bad.arg(), "--x", "a", "--y", "b"]);
    assert!(
        err.contains("line 3") && err.contains("column 2") && err.contains("oops"),
        "{err}"
    );

    let empty_cell = TempFile::with("empty.csv", b"a,b\n1,2\n,4\n");
    let err = fails(2, &["columns", empty_cell.arg()]);
    assert!(err.contains("empty cell"), "{err}");

    let ragged = TempFile::with("ragged.csv", b"a,b\n1,2\n3\n");
    fails(2, &["columns", ragged.arg()]);

    let obj = TempFile::with("obj.npy", &npy("|O", false, &[2], &[0u8; 16]));
    let err = fails(2, &["columns", obj.arg()]);
    assert!(err.contains("object arrays"), "{err}");

    let truncated = TempFile::with("trunc.npy", &npy("<f8", false, &[10], &[0u8; 16]));
    fails(2, &["columns", truncated.arg()]);

    let garbage = TempFile::with("garbage.npy", b"this is not numpy at all");
    fails(2, &["columns", garbage.arg()]);
    let garbage_zip = TempFile::with("garbage.npz", b"PK\x03\x04 broken");
    fails(2, &["columns", garbage_zip.arg()]);

    let empty = TempFile::with("empty.npz", &npz(&[], false));
    fails(2, &["columns", empty.arg()]);
}

#[test]
fn bad_columns_and_options_give_one_line_and_exit_two() {
    let cols = gaussian_pair(50, 0.5, 4);
    let f = TempFile::with(
        "opts.csv",
        csv_text(&["alpha", "beta", "gamma"], &cols).as_bytes(),
    );
    let err = fails(2, &["mi", f.arg(), "--x", "alpha", "--y", "delta"]);
    assert!(
        err.contains("unknown column 'delta'") && err.contains("alpha, beta, gamma"),
        "{err}"
    );
    fails(2, &["mi", f.arg(), "--x", "7", "--y", "beta"]);
    fails(2, &["mi", f.arg(), "--x", "alpha"]);
    fails(
        2,
        &["mi", f.arg(), "--x", "alpha", "--y", "beta", "--k", "0"],
    );
    fails(
        2,
        &["mi", f.arg(), "--x", "alpha", "--y", "beta", "--k", "many"],
    );
    fails(
        2,
        &[
            "mi",
            f.arg(),
            "--x",
            "alpha",
            "--y",
            "beta",
            "--algorithm",
            "3",
        ],
    );
    fails(
        2,
        &[
            "mi",
            f.arg(),
            "--x",
            "alpha",
            "--y",
            "beta",
            "--z",
            "gamma",
            "--algorithm",
            "2",
        ],
    );
    fails(
        2,
        &["mi", f.arg(), "--x", "alpha", "--y", "beta", "--bogus"],
    );
    // k not smaller than N is the library's error, still one line and exit 2.
    fails(
        2,
        &["mi", f.arg(), "--x", "alpha", "--y", "beta", "--k", "50"],
    );
    fails(
        2,
        &[
            "select",
            f.arg(),
            "--target",
            "beta",
            "--auto",
            "--theta-a",
            "0.1",
        ],
    );
    fails(
        2,
        &["select", f.arg(), "--target", "beta", "--alpha", "0.1"],
    );
    fails(
        2,
        &[
            "select",
            f.arg(),
            "--target",
            "beta",
            "--auto",
            "--alpha",
            "1.5",
        ],
    );
    fails(
        2,
        &["select", f.arg(), "--target", "beta", "--max-delay", "60"],
    );
    fails(2, &["frobnicate"]);
    fails(2, &[]);
}

#[test]
fn non_finite_values_are_an_error_not_a_crash() {
    let f = TempFile::with("nan.csv", b"a,b\n1,2\n2,nan\n3,1\n4,5\n5,3\n6,2\n");
    let err = fails(2, &["mi", f.arg(), "--x", "a", "--y", "b", "--k", "1"]);
    assert!(
        err.to_lowercase().contains("non-finite") || err.contains("NaN"),
        "{err}"
    );
}

#[test]
fn an_unwritable_json_output_exits_one() {
    let f = TempFile::with("w.npz", &replay_npz(200, false, true));
    let select_into =
        |json: &str| fails(1, &["select", f.arg(), "--max-delay", "1", "--json", json]);
    // refused before the estimates, naming the missing folder
    let err = select_into("/nonexistent/dir/out.json");
    assert!(err.contains("/nonexistent/dir is not a folder"), "{err}");
    // a missing input is still the input's error (exit 2), whatever --json names
    let missing = [
        "select",
        "/nonexistent/in.npz",
        "--json",
        "/nonexistent/dir/out.json",
    ];
    let err = fails(2, &missing);
    assert!(err.contains("/nonexistent/in.npz"), "{err}");
    // a write that fails after the estimates (here: --json names a folder) exits 1 too
    let dir = std::env::temp_dir().join(format!("knnmi-cli-test-{}-dir", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let err = select_into(dir.to_str().unwrap());
    std::fs::remove_dir(&dir).unwrap();
    assert!(err.contains("cannot"), "{err}");
}
