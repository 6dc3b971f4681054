//! Result files of a sweep (CSV, JSON) and the early check of the output directory.
//!
//! # Design
//! A [`SweepResult`] is one frequency axis and one |T| curve per (mode, plant), each with
//! the stability verdict of its loop (`stable`). CSV is wide (one row per frequency, one
//! column `T_<mode>_<plant>` per curve, then one column `stable_<mode>_<plant>` per curve
//! holding 1 for a stable loop and 0 for an unstable one, so every cell stays a number, then
//! the oracle's |T| and every curve's ratios to the oracle and to the fixed law where they
//! exist) for spreadsheets and gnuplot; JSON is the struct as is (NaN, e.g. an unstable run
//! or a ratio band without points, becomes `null`).
//! [`prepare_out_dir`] runs before any simulation, so a typo in `--out` fails in
//! milliseconds rather than after a 10-minute sweep.
//!
//! Complete and incomplete runs ([`OutputFiles`], [`RunStatus`]), the same for every command:
//! - a run owns its output directory while it writes it: [`OutputFiles::prepare`] creates
//!   [`LOCK_FILE`] in it with `create_new` (holding its pid; removed when the run ends, and
//!   taken over when the pid it names is no longer alive, so a killed run leaves no lasting
//!   lock), and a second run on the same directory is refused with an error naming the
//!   directory and the other run's pid;
//! - at start, the `.partial` files of an earlier run are removed; the final-named files of
//!   an earlier complete run are left alone until this run completes, so an interrupted or
//!   failed run never destroys a complete one;
//! - every file is written under its partial name, `sweep.csv` as `sweep.partial.csv`
//!   ([`partial_path`]; a log from its creation, results at the end) and renamed to its final
//!   name only when the run completed. A run stopped by a signal leaves `*.partial.*` files
//!   (finished and readable, holding what was done); a run killed outright (SIGKILL, power
//!   loss) leaves a partial log without its footer, which `havis mcap recover` repairs. A
//!   file without `.partial.` in its name is always from a complete run; when a run
//!   completes, its files replace the earlier run's (rename is atomic) and an earlier run's
//!   file this run did not write is removed, so the final names are one run's;
//! - JSON results also say it inside: `"complete"`, and for an interrupted run
//!   `"interrupted_by"` (the signal) and `"interrupted_at"` (how far it got); MCAP logs
//!   carry the same as the metadata record `run` ([`crate::mcap_log::RUN_METADATA`]).

use core::fmt;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A curve's ratio to a reference curve (the oracle's, the fixed law's) on the same plant,
/// summarised.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RatioSummary {
    /// Largest ratio over the frequencies (NaN points skipped; NaN when there are none).
    pub max: f64,
    /// Where, Hz.
    pub max_hz: f64,
    /// Median |T| over the reference's median |T| in each of
    /// [`crate::evaluate::RATIO_BANDS_HZ`] (the bands of `havis evaluate`'s ratios); NaN
    /// for a band without sweep points.
    pub band_ratio: Vec<f64>,
}

/// One |T|(f) curve of a sweep.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepCurve {
    /// Controller mode (`uncontrolled`, `linear`, `hybrid`).
    pub mode: String,
    /// Plant variant (`nominal`, `drifted`).
    pub plant: String,
    /// |X1/X0| at each frequency of [`SweepResult::freq_hz`].
    pub transmissibility: Vec<f64>,
    /// The digital-loop verdict of this mode's linear law on this plant (the passive plant
    /// for `uncontrolled`): an unstable loop's |T| is not a steady state.
    pub stable: bool,
    /// |T| over the oracle's |T| on the same plant at each frequency (the oracle:
    /// `hybrid-fixed` designed on the simulated plant, [`SweepResult::oracle`]); empty when no
    /// oracle ran.
    #[serde(default)]
    pub oracle_ratio: Vec<f64>,
    /// The summary of `oracle_ratio` (`null` when no oracle ran).
    #[serde(default)]
    pub oracle_summary: Option<RatioSummary>,
    /// |T| over the fixed law's (`hybrid-fixed` on the design model) on the same plant at
    /// each frequency; empty when that curve was not swept.
    #[serde(default)]
    pub fixed_ratio: Vec<f64>,
    /// The summary of `fixed_ratio`.
    #[serde(default)]
    pub fixed_summary: Option<RatioSummary>,
}

impl SweepCurve {
    /// Column name in the CSV and label in plots: `<mode>_<plant>`.
    pub fn name(&self) -> String {
        format!("{}_{}", self.mode, self.plant)
    }

    /// Largest |T| and its index (NaN values skipped); `None` if all are NaN.
    pub fn peak(&self) -> Option<(usize, f64)> {
        self.transmissibility.iter().copied().enumerate().filter(|(_, t)| !t.is_nan()).fold(None, |best, (i, t)| {
            match best {
                Some((_, b)) if b >= t => best,
                _ => Some((i, t)),
            }
        })
    }
}

/// A whole sweep: the frequencies and one curve per (mode, plant).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// Sweep frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// One curve per (mode, plant), each as long as `freq_hz`.
    pub curves: Vec<SweepCurve>,
    /// The oracle on each plant it ran on (mode `hybrid-fixed`, designed on that plant):
    /// empty when `[sweep] oracle = false`, or when the design model is already the truth and
    /// `hybrid-fixed` was swept (that curve is then the oracle). Not among the curves: not
    /// in the plot, the log, or the `T_` columns (its own are `T_oracle_<plant>`).
    #[serde(default)]
    pub oracle: Vec<SweepCurve>,
    /// Why an oracle did not run where it should have (cannot be designed or built).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub oracle_notes: Vec<String>,
}

/// Why a result file or the output directory failed.
#[derive(Debug)]
pub struct OutputError {
    /// The file or directory concerned.
    pub path: PathBuf,
    /// What was being done (`"create directory"`, `"write"` ...).
    pub action: &'static str,
    /// The cause.
    pub source: std::io::Error,
}

impl fmt::Display for OutputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot {} {}: {}", self.action, self.path.display(), self.source)
    }
}

impl std::error::Error for OutputError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.source)
    }
}

fn io_err<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> OutputError + 'a {
    move |source| OutputError { path: path.to_path_buf(), action, source }
}

/// Prefix of the probe file [`prepare_out_dir`] writes and removes; the process id follows
/// (`.havis-write-probe.<pid>`), so that two runs never remove each other's.
pub const PROBE_FILE: &str = ".havis-write-probe";

/// Name of the lock file of an output directory (holds the pid of the run writing it).
pub const LOCK_FILE: &str = ".havis.lock";

/// Create `dir` (and parents) if needed and prove it writable by writing and removing a probe
/// file. Call before any work; the error names the path and the failing step.
pub fn prepare_out_dir(dir: &Path) -> Result<PathBuf, OutputError> {
    // Something that is not a directory where the directory should be: said as such, not as
    // create_dir_all's "File exists".
    if let Ok(m) = fs::metadata(dir) {
        if !m.is_dir() {
            return Err(OutputError {
                path: dir.to_path_buf(),
                action: "use as output directory",
                source: std::io::Error::other(format!(
                    "it exists and is {}, not a directory",
                    crate::input::kind_of(&m.file_type())
                )),
            });
        }
    }
    fs::create_dir_all(dir).map_err(io_err(dir, "create directory"))?;
    if !dir.is_dir() {
        return Err(OutputError {
            path: dir.to_path_buf(),
            action: "use as output directory",
            source: std::io::Error::other("not a directory"),
        });
    }
    let probe = dir.join(format!("{PROBE_FILE}.{}", std::process::id()));
    fs::write(&probe, b"probe").map_err(io_err(&probe, "write a file in the output directory"))?;
    fs::remove_file(&probe).map_err(io_err(&probe, "remove the probe file"))?;
    Ok(dir.to_path_buf())
}

/// The exclusive lock of an output directory, held as long as this value lives.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
}

/// Whether process `pid` is alive, where the OS can say (Linux `/proc`); `true` where it
/// cannot, so that an unknown holder is never overridden.
fn alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    Path::new(&format!("/proc/{pid}")).exists()
}

impl DirLock {
    /// Take the lock of `dir` (see the module doc); refused if another live process holds
    /// it. The lock file is created with `create_new` (atomic: of two runs, one creates it);
    /// one left by a run that died (its pid gone) is taken over.
    pub fn acquire(dir: &Path) -> Result<Self, OutputError> {
        let path = dir.join(LOCK_FILE);
        for _ in 0..16 {
            match fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    f.write_all(format!("{}\n", std::process::id()).as_bytes())
                        .map_err(io_err(&path, "write the lock file"))?;
                    return Ok(Self { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = fs::read_to_string(&path).unwrap_or_default();
                    let pid = text.trim().parse::<u32>().ok();
                    match pid {
                        // A holder that died (SIGKILL, power loss): its lock is stale.
                        Some(p) if !alive(p) => {
                            let _ = fs::remove_file(&path);
                        }
                        // Being written by its creator right now: look again.
                        None if text.is_empty() => std::thread::sleep(std::time::Duration::from_millis(20)),
                        _ => {
                            let who = pid.map_or("another run".to_owned(), |p| format!("another run (pid {p})"));
                            return Err(OutputError {
                                path: dir.to_path_buf(),
                                action: "use as output directory",
                                source: std::io::Error::new(
                                    std::io::ErrorKind::WouldBlock,
                                    format!(
                                        "{who} is writing it (lock file {LOCK_FILE}); wait for it or give another --out"
                                    ),
                                ),
                            });
                        }
                    }
                }
                Err(e) => return Err(OutputError { path, action: "create the lock file", source: e }),
            }
        }
        Err(OutputError { path, action: "lock", source: std::io::Error::other("the lock file keeps changing") })
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// The mark of a file whose run has not completed, put before its extension.
pub const PARTIAL_MARK: &str = "partial";

/// The in-progress name of `path`: `sweep.csv` -> `sweep.partial.csv` (the extension stays
/// last, so tools that go by it, the PNG encoder, file dialogs filtering `*.mcap`, still
/// work); a name without extension gets `.partial` appended.
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let new = match name.rsplit_once('.') {
        Some((stem, ext)) if !stem.is_empty() => format!("{stem}.{PARTIAL_MARK}.{ext}"),
        _ => format!("{name}.{PARTIAL_MARK}"),
    };
    path.with_file_name(new)
}

/// How a run ended, as written into its result files.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunStatus {
    /// The run did all it was asked to.
    pub complete: bool,
    /// The signal that stopped it (`"SIGINT"`, `"SIGTERM"`, `"SIGHUP"`), if one did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interrupted_by: Option<String>,
    /// How far it got (`"312 of 600 points"`, `"t = 1.2345 s of 3 s"`), if interrupted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interrupted_at: Option<String>,
}

impl RunStatus {
    /// A run that completed.
    pub fn complete() -> Self {
        Self { complete: true, interrupted_by: None, interrupted_at: None }
    }

    /// A run stopped by `signal` after `at`.
    pub fn interrupted(signal: &str, at: impl Into<String>) -> Self {
        Self { complete: false, interrupted_by: Some(signal.to_owned()), interrupted_at: Some(at.into()) }
    }

    /// As `key -> value` strings (for an MCAP metadata record).
    pub fn to_map(&self) -> std::collections::BTreeMap<String, String> {
        let mut m = std::collections::BTreeMap::new();
        m.insert("complete".to_owned(), self.complete.to_string());
        if let Some(s) = &self.interrupted_by {
            m.insert("interrupted_by".to_owned(), s.clone());
        }
        if let Some(s) = &self.interrupted_at {
            m.insert("interrupted_at".to_owned(), s.clone());
        }
        m
    }
}

/// The files one command writes into its output directory (see the module doc), and the
/// directory's lock while the value lives.
#[derive(Clone, Debug)]
pub struct OutputFiles {
    dir: PathBuf,
    names: Vec<String>,
    _lock: std::sync::Arc<DirLock>,
}

impl OutputFiles {
    /// [`prepare_out_dir`] on `dir`, take its lock ([`DirLock`]), then remove the partial
    /// name of every name (left by an earlier run). Call before any work.
    pub fn prepare(dir: &Path, names: &[&str]) -> Result<Self, OutputError> {
        let dir = prepare_out_dir(dir)?;
        let lock = DirLock::acquire(&dir)?;
        let me = Self { dir, names: names.iter().map(|n| (*n).to_owned()).collect(), _lock: std::sync::Arc::new(lock) };
        for n in &me.names {
            let p = partial_path(&me.dir.join(n));
            match fs::remove_file(&p) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(OutputError { path: p, action: "remove the earlier run's", source: e }),
            }
        }
        Ok(me)
    }

    /// The output directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Where to write `name` while the run is in progress: its [`partial_path`] in the
    /// output directory.
    pub fn partial(&self, name: &str) -> PathBuf {
        debug_assert!(self.names.iter().any(|n| n == name), "{name} not declared");
        partial_path(&self.dir.join(name))
    }

    /// End the run: if `status.complete`, rename every partial file that exists to its
    /// final name (and remove an earlier run's final file this run did not write); else
    /// leave them partial and every final-named file as it was. Returns the paths of the
    /// files the run left, in declaration order.
    pub fn finish(&self, status: &RunStatus) -> Result<Vec<PathBuf>, OutputError> {
        let mut left = Vec::new();
        for n in &self.names {
            let part = partial_path(&self.dir.join(n));
            let fin = self.dir.join(n);
            if !part.exists() {
                if status.complete {
                    match fs::remove_file(&fin) {
                        Ok(()) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                        Err(e) => return Err(OutputError { path: fin, action: "remove the earlier run's", source: e }),
                    }
                }
                continue;
            }
            if status.complete {
                fs::rename(&part, &fin).map_err(io_err(&part, "rename to its final name"))?;
                left.push(fin);
            } else {
                left.push(part);
            }
        }
        Ok(left)
    }
}

/// Write `value` as pretty JSON to `path` with the fields of `status` added at the top
/// level (`complete` replaced if `value` has one). `value` must serialize as an object.
pub fn write_json_with_status<T: Serialize>(path: &Path, value: &T, status: &RunStatus) -> Result<(), OutputError> {
    let enc = |e: serde_json::Error| OutputError {
        path: path.to_path_buf(),
        action: "encode JSON for",
        source: std::io::Error::other(e),
    };
    let mut v = serde_json::to_value(value).map_err(enc)?;
    let serde_json::Value::Object(obj) = &mut v else {
        return Err(enc(serde::ser::Error::custom("not a JSON object")));
    };
    let serde_json::Value::Object(st) = serde_json::to_value(status).map_err(enc)? else {
        return Err(enc(serde::ser::Error::custom("status is not a JSON object")));
    };
    obj.extend(st);
    let mut text = serde_json::to_string_pretty(&v).map_err(enc)?;
    text.push('\n');
    fs::write(path, text).map_err(io_err(path, "write"))
}

impl SweepResult {
    /// The curve of `mode` on `plant`, if swept.
    pub fn curve(&self, mode: &str, plant: &str) -> Option<&SweepCurve> {
        self.curves.iter().find(|c| c.mode == mode && c.plant == plant)
    }

    /// The CSV text: header `freq_hz,T_<mode>_<plant>,...,stable_<mode>_<plant>,...`, then,
    /// where they exist, `T_oracle_<plant>` (the oracle's |T|), `oracle_ratio_<mode>_<plant>`
    /// and `fixed_ratio_<mode>_<plant>` (a curve's ratios per frequency); one row per
    /// frequency, values in shortest round-trip form (`NaN` for a missing value), `stable_*`
    /// 1 (stable) or 0 (unstable) on every row.
    pub fn to_csv(&self) -> String {
        let at = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(f64::NAN).to_string();
        let mut s = String::from("freq_hz");
        for c in &self.curves {
            s.push_str(",T_");
            s.push_str(&c.name());
        }
        for c in &self.curves {
            s.push_str(",stable_");
            s.push_str(&c.name());
        }
        for o in &self.oracle {
            s.push_str(",T_oracle_");
            s.push_str(&o.plant);
        }
        let with = |f: fn(&SweepCurve) -> &Vec<f64>| self.curves.iter().filter(move |c| !f(c).is_empty());
        for c in with(|c| &c.oracle_ratio) {
            s.push_str(",oracle_ratio_");
            s.push_str(&c.name());
        }
        for c in with(|c| &c.fixed_ratio) {
            s.push_str(",fixed_ratio_");
            s.push_str(&c.name());
        }
        s.push('\n');
        for (i, f) in self.freq_hz.iter().enumerate() {
            s.push_str(&f.to_string());
            for c in &self.curves {
                s.push(',');
                s.push_str(&at(&c.transmissibility, i));
            }
            for c in &self.curves {
                s.push_str(if c.stable { ",1" } else { ",0" });
            }
            for o in &self.oracle {
                s.push(',');
                s.push_str(&at(&o.transmissibility, i));
            }
            for c in with(|c| &c.oracle_ratio) {
                s.push(',');
                s.push_str(&at(&c.oracle_ratio, i));
            }
            for c in with(|c| &c.fixed_ratio) {
                s.push(',');
                s.push_str(&at(&c.fixed_ratio, i));
            }
            s.push('\n');
        }
        s
    }

    /// Write [`SweepResult::to_csv`] to `path`.
    pub fn write_csv(&self, path: &Path) -> Result<(), OutputError> {
        fs::write(path, self.to_csv()).map_err(io_err(path, "write"))
    }

    /// Write the result as pretty JSON to `path`, with the fields of `status`.
    pub fn write_json_with_status(&self, path: &Path, status: &RunStatus) -> Result<(), OutputError> {
        write_json_with_status(path, self, status)
    }

    /// Write the result as pretty JSON to `path`.
    pub fn write_json(&self, path: &Path) -> Result<(), OutputError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| OutputError {
            path: path.to_path_buf(),
            action: "encode JSON for",
            source: std::io::Error::other(e),
        })?;
        let mut f = fs::File::create(path).map_err(io_err(path, "create"))?;
        f.write_all(text.as_bytes()).and_then(|_| f.write_all(b"\n")).map_err(io_err(path, "write"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("havis-sim-output-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    fn sample() -> SweepResult {
        SweepResult {
            freq_hz: vec![0.5, 1.0, 1.5],
            curves: vec![
                SweepCurve {
                    mode: "uncontrolled".into(),
                    plant: "nominal".into(),
                    transmissibility: vec![1.01, 1.03, 1.08],
                    stable: true,
                    ..Default::default()
                },
                SweepCurve {
                    mode: "hybrid".into(),
                    plant: "drifted".into(),
                    transmissibility: vec![0.2, f64::NAN, 0.25],
                    stable: false,
                    ..Default::default()
                },
            ],
            oracle: Vec::new(),
            oracle_notes: Vec::new(),
        }
    }

    #[test]
    fn csv_has_header_and_rows() {
        let csv = sample().to_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "freq_hz,T_uncontrolled_nominal,T_hybrid_drifted,stable_uncontrolled_nominal,stable_hybrid_drifted"
        );
        assert_eq!(lines[1], "0.5,1.01,0.2,1,0");
        assert_eq!(lines[2], "1,1.03,NaN,1,0");
        assert_eq!(lines.len(), 4);
    }

    #[test]
    fn json_round_trips_and_nan_is_null() {
        let d = tmp("json");
        prepare_out_dir(&d).unwrap();
        let p = d.join("sweep.json");
        let r = sample();
        r.write_json(&p).unwrap();
        let text = fs::read_to_string(&p).unwrap();
        assert!(text.contains("null"));
        let back: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back["curves"][1]["mode"], "hybrid");
        assert_eq!(
            (back["curves"][0]["stable"].clone(), back["curves"][1]["stable"].clone()),
            (true.into(), false.into())
        );
        assert_eq!(back["freq_hz"][2], 1.5);
        r.write_csv(&d.join("sweep.csv")).unwrap();
        assert!(fs::read_to_string(d.join("sweep.csv")).unwrap().starts_with("freq_hz,"));
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn peak_skips_nan() {
        let r = sample();
        assert_eq!(r.curves[0].peak(), Some((2, 1.08)));
        assert_eq!(r.curves[1].peak(), Some((2, 0.25)));
        assert_eq!(r.curve("hybrid", "drifted").unwrap().mode, "hybrid");
        assert!(r.curve("linear", "nominal").is_none());
    }

    #[test]
    fn out_dir_is_created_and_probed() {
        let d = tmp("nested").join("a/b");
        assert_eq!(prepare_out_dir(&d).unwrap(), d);
        assert!(d.is_dir());
        assert_eq!(fs::read_dir(&d).unwrap().count(), 0, "probe removed");
        fs::remove_dir_all(d.parent().unwrap().parent().unwrap()).unwrap();
    }

    #[test]
    fn partials_go_at_start_finals_only_when_complete() {
        let d = tmp("partial");
        fs::create_dir_all(&d).unwrap();
        for n in ["a.csv", "a.partial.csv", "b.json", "c.png", "other.txt"] {
            fs::write(d.join(n), b"old").unwrap();
        }
        let files = OutputFiles::prepare(&d, &["a.csv", "b.json", "c.png"]).unwrap();
        assert!(!d.join("a.partial.csv").exists(), "an earlier partial goes at start");
        assert!(d.join("a.csv").exists() && d.join("b.json").exists(), "an earlier complete run stays");
        assert!(d.join("other.txt").exists(), "only the command's own files are touched");
        fs::write(files.partial("a.csv"), b"new").unwrap();
        let st = RunStatus::interrupted("SIGTERM", "1 of 2 points");
        write_json_with_status(&files.partial("b.json"), &sample(), &st).unwrap();
        let left = files.finish(&st).unwrap();
        assert_eq!(left, vec![d.join("a.partial.csv"), d.join("b.partial.json")]);
        assert_eq!(fs::read(d.join("a.csv")).unwrap(), b"old", "an interrupted run overwrites nothing");
        let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&left[1]).unwrap()).unwrap();
        assert_eq!((v["complete"].clone(), v["interrupted_by"].clone()), (false.into(), "SIGTERM".into()));
        assert_eq!(v["curves"][0]["mode"], "uncontrolled");
        let left = files.finish(&RunStatus::complete()).unwrap();
        assert_eq!(left, vec![d.join("a.csv"), d.join("b.json")]);
        assert_eq!(fs::read(d.join("a.csv")).unwrap(), b"new");
        assert!(!d.join("a.partial.csv").exists());
        assert!(!d.join("c.png").exists(), "the earlier run's file this run did not write goes");
        assert_eq!(partial_path(Path::new("x/live.mcap")), Path::new("x/live.partial.mcap"));
        assert_eq!(partial_path(Path::new("x/notes")), Path::new("x/notes.partial"));
        drop(files);
        assert!(!d.join(LOCK_FILE).exists(), "the lock goes with its run");
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_second_run_on_one_dir_is_refused_by_name_and_pid() {
        let d = tmp("lock");
        let first = OutputFiles::prepare(&d, &["a.csv"]).unwrap();
        let e = DirLock::acquire(&d).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(&d.display().to_string()), "{msg}");
        assert!(msg.contains(&format!("pid {}", std::process::id())), "{msg}");
        drop(first);
        // A lock left by a process that is gone (pid beyond Linux's pid_max, 2^22) is stale.
        if Path::new("/proc/self").exists() {
            fs::write(d.join(LOCK_FILE), "4194305\n").unwrap();
            drop(OutputFiles::prepare(&d, &["a.csv"]).unwrap());
        }
        let again = OutputFiles::prepare(&d, &["a.csv"]).unwrap();
        drop(again);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn unusable_out_dir_names_the_path() {
        // A regular file where the directory should be: refused whatever the user's rights.
        let d = tmp("file");
        fs::create_dir_all(&d).unwrap();
        let f = d.join("not-a-dir");
        fs::write(&f, b"x").unwrap();
        let e = prepare_out_dir(&f.join("sub")).unwrap_err();
        assert!(e.to_string().contains("not-a-dir"), "{e}");
        assert_eq!(e.action, "create directory");
        let e = prepare_out_dir(&f).unwrap_err();
        assert!(e.to_string().contains("not-a-dir"), "{e}");
        assert!(e.to_string().contains("is a regular file, not a directory"), "{e}");
        assert!(!e.to_string().contains("File exists"), "{e}");
        fs::remove_dir_all(&d).unwrap();
    }
}
