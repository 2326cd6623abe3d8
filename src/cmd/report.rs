//! `ccp report`: the paper's tables and figures from sessions.
//!
//! One analysis path, from files: `--from DIR` reads the sessions and Θ files named by
//! [`ccp::report::plan`]; without it, the stage first makes them in `OUT/sessions/` by running
//! this same `ccp` executable with the arguments a user would type (two at a time, each one's
//! standard error kept in `NAME.log` beside its output), then reads them the same way. Every
//! output file is written atomically. A missing file is named with the command that makes it;
//! a session of another format version, or one made with other settings than the plan's, is
//! refused by name. Exit code 2 for every error.

use super::io::{read_input, Output};
use anyhow::{anyhow, bail, Context, Result};
use ccp::report::digest::{digest, Digest};
use ccp::report::plan::{Arg, Job, Plan, CONFIGS};
use ccp::report::{figures, render, results, MetadataMismatch};
use ccp::theta::ParamsFile;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};

/// Arguments of `ccp report`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folder of the report (created if missing).
    #[arg(long, value_name = "DIR", default_value = "report")]
    pub out: PathBuf,
    /// Read the sessions and Θ files here instead of running the experiments.
    #[arg(long, value_name = "SESSIONS_DIR")]
    pub from: Option<PathBuf>,
    /// Seeds 1..=N [default: 5; 1 with --quick].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: Option<u64>,
    /// Shortened learning and walks (a smoke test of the whole report, seconds not minutes).
    #[arg(long)]
    pub quick: bool,
    /// Stages run at a time when making the sessions.
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: u64,
    /// Print the commands that make the sessions (paths under --from, or OUT/sessions) and exit.
    #[arg(long)]
    pub plan: bool,
}

/// Where the shipped configurations are named in printed commands.
const CONFIG_DIR: &str = "data/config";

/// Runs the stage.
pub fn run(args: &Args) -> Result<()> {
    let plan = Plan {
        seeds: (1..=args.seeds.unwrap_or(if args.quick { 1 } else { 5 })).collect(),
        quick: args.quick,
    };
    let jobs = plan.jobs();
    let sessions = args
        .from
        .clone()
        .unwrap_or_else(|| args.out.join("sessions"));
    let shown = sessions.display().to_string();
    if args.plan {
        for j in &jobs {
            println!("{}", j.command(&shown, CONFIG_DIR));
        }
        return Ok(());
    }
    prepare_out(&args.out)?;
    if args.from.is_none() {
        make_sessions(&jobs, &sessions, args.jobs as usize)?;
    }
    let missing: Vec<&Job> = jobs
        .iter()
        .filter(|j| j.outputs.iter().any(|o| !sessions.join(o).is_file()))
        .collect();
    if let Some(first) = missing.first() {
        let file = first
            .outputs
            .iter()
            .find(|o| !sessions.join(o).is_file())
            .map_or(String::new(), |o| sessions.join(o).display().to_string());
        bail!(
            "{file}: missing ({} of the {} experiments are); make it with\n  {}\n\
             (or make them all: `ccp report{} --out DIR` runs every experiment, `make reproduce` the full set)",
            missing.len(),
            jobs.len(),
            first.command(&shown, CONFIG_DIR),
            if plan.quick { " --quick" } else { "" }
        );
    }
    let (digests, thetas) = read_all(&jobs, &sessions, &shown, args.jobs as usize)?;
    let inputs = results::Inputs {
        sessions: &digests,
        thetas: &thetas,
    };
    let r = results::build(&plan, &inputs)?;
    let commands: Vec<String> = jobs.iter().map(|j| j.command(&shown, CONFIG_DIR)).collect();
    let made_by = made_by(args);
    let mut files: Vec<(String, Vec<u8>)> = vec![
        (
            "report.md".into(),
            render::markdown(&r, &commands, &made_by).into_bytes(),
        ),
        (
            "results.json".into(),
            (serde_json::to_string_pretty(&r).context("results.json")? + "\n").into_bytes(),
        ),
    ];
    files.extend(render::csvs(&r)?);
    for (name, svg) in figures::all(&r, &inputs)? {
        files.push((name, svg.into_bytes()));
    }
    for (name, bytes) in &files {
        let path = args.out.join(name);
        Output::create(Some(&path), &[])?.commit(bytes)?;
    }
    eprintln!(
        "ccp report: {} ({} files, {} sessions, seeds {:?}); claims holding: {} of {}",
        args.out.join("report.md").display(),
        files.len(),
        digests.len(),
        plan.seeds,
        r.claims.iter().filter(|c| c.holds).count(),
        r.claims.len()
    );
    Ok(())
}

fn made_by(args: &Args) -> String {
    let mut s = String::from("ccp report");
    if let Some(f) = &args.from {
        s.push_str(&format!(" --from {}", f.display()));
    }
    if args.quick {
        s.push_str(" --quick");
    }
    if let Some(n) = args.seeds {
        s.push_str(&format!(" --seeds {n}"));
    }
    s
}

/// Creates the output folder and checks that files can be written in it, before any work.
fn prepare_out(out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create the output folder", out.display()))?;
    tempfile::Builder::new()
        .prefix(".ccp-")
        .tempfile_in(out)
        .with_context(|| format!("{}: cannot write into the output folder", out.display()))?;
    Ok(())
}

/// Runs every job into `dir` with this executable, `parallel` at a time, in dependency order.
fn make_sessions(jobs: &[Job], dir: &Path, parallel: usize) -> Result<()> {
    let config_dir = dir.join("config");
    std::fs::create_dir_all(&config_dir).with_context(|| {
        format!(
            "{}: cannot create the sessions folder",
            config_dir.display()
        )
    })?;
    for (name, text) in CONFIGS {
        Output::create(Some(&config_dir.join(name)), &[])?.commit(text.as_bytes())?;
    }
    let exe = std::env::current_exe().context("finding the ccp executable to run the stages")?;
    eprintln!(
        "ccp report: making {} sessions and Θ files in {}, {parallel} at a time",
        jobs.len(),
        dir.display()
    );
    let state = Mutex::new(Queue {
        started: vec![false; jobs.len()],
        done: std::collections::BTreeSet::new(),
        running: 0,
        finished: 0,
        error: None,
    });
    let wake = Condvar::new();
    std::thread::scope(|s| {
        for _ in 0..parallel.max(1) {
            s.spawn(|| worker(jobs, dir, &exe, &state, &wake));
        }
    });
    let q = state
        .into_inner()
        .map_err(|_| anyhow!("a stage runner panicked"))?;
    match q.error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

struct Queue {
    started: Vec<bool>,
    done: std::collections::BTreeSet<String>,
    running: usize,
    finished: usize,
    error: Option<anyhow::Error>,
}

fn worker(jobs: &[Job], dir: &Path, exe: &Path, state: &Mutex<Queue>, wake: &Condvar) {
    loop {
        let Ok(mut q) = state.lock() else { return };
        let next = loop {
            if q.error.is_some() {
                return;
            }
            let ready = (0..jobs.len())
                .find(|&i| !q.started[i] && jobs[i].inputs.iter().all(|f| q.done.contains(f)));
            match ready {
                Some(i) => break i,
                None if q.started.iter().all(|s| *s) || q.running == 0 => return,
                None => match wake.wait(q) {
                    Ok(g) => q = g,
                    Err(_) => return,
                },
            }
        };
        q.started[next] = true;
        q.running += 1;
        drop(q);
        let outcome = run_job(&jobs[next], dir, exe);
        let Ok(mut q) = state.lock() else { return };
        q.running -= 1;
        q.finished += 1;
        match outcome {
            Ok(()) => {
                eprintln!(
                    "  [{}/{}] {}",
                    q.finished,
                    jobs.len(),
                    jobs[next].outputs.join(", ")
                );
                q.done.extend(jobs[next].outputs.iter().cloned());
            }
            Err(e) => {
                q.error.get_or_insert(e);
            }
        }
        wake.notify_all();
    }
}

/// Runs one stage in `dir`; exit code 1 of `run` (the safe state) is a result.
fn run_job(job: &Job, dir: &Path, exe: &Path) -> Result<()> {
    let words: Vec<String> = job
        .args
        .iter()
        .map(|a| match a {
            Arg::Lit(s) | Arg::File(s) => s.clone(),
            Arg::Config(c) => format!("config/{c}"),
        })
        .collect();
    let out = std::process::Command::new(exe)
        .args(&words)
        .current_dir(dir)
        .stdin(std::process::Stdio::null())
        .output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    let log = dir.join(format!("{}.log", job.outputs[0]));
    std::fs::write(&log, &out.stderr)
        .with_context(|| format!("{}: cannot write", log.display()))?;
    match out.status.code() {
        Some(0) => Ok(()),
        Some(1) if job.safe_stop_is_a_result() => Ok(()),
        _ => {
            let stderr = String::from_utf8_lossy(&out.stderr);
            let tail: Vec<&str> = stderr.lines().rev().take(8).collect();
            bail!(
                "`{}` failed ({}):\n{}",
                job.command(
                    &dir.display().to_string(),
                    &dir.join("config").display().to_string()
                ),
                out.status,
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            )
        }
    }
}

type Read = (BTreeMap<String, Digest>, BTreeMap<String, ParamsFile>);

/// Digests every session and parses every Θ file of `jobs`, `parallel` sessions at a time.
fn read_all(jobs: &[Job], dir: &Path, shown: &str, parallel: usize) -> Result<Read> {
    let mut sessions = Vec::new();
    let mut thetas = BTreeMap::new();
    for job in jobs {
        for o in &job.outputs {
            if o.ends_with(".mcap") {
                sessions.push((o.clone(), job));
            } else {
                let input = read_input(&dir.join(o))?;
                let f = ParamsFile::parse(input.text()?).with_context(|| input.name.clone())?;
                thetas.insert(o.clone(), f);
            }
        }
    }
    // Sessions are taken in plan order and no new one is started after a failure, so the
    // error reported is the first in plan order, however the threads were scheduled.
    let next = Mutex::new(0usize);
    let failed = std::sync::atomic::AtomicBool::new(false);
    let out: Mutex<Vec<(usize, String, Result<Digest>)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..parallel.max(1) {
            s.spawn(|| loop {
                let i = {
                    let Ok(mut n) = next.lock() else { return };
                    *n += 1;
                    *n - 1
                };
                let Some((name, job)) = sessions.get(i) else {
                    return;
                };
                if failed.load(std::sync::atomic::Ordering::SeqCst) {
                    return;
                }
                let r = read_session(&dir.join(name), job, shown);
                if r.is_err() {
                    failed.store(true, std::sync::atomic::Ordering::SeqCst);
                }
                if let Ok(mut o) = out.lock() {
                    o.push((i, name.clone(), r));
                }
            });
        }
    });
    let mut list = out
        .into_inner()
        .map_err(|_| anyhow!("a session reader panicked"))?;
    list.sort_by_key(|x| x.0);
    let mut digests = BTreeMap::new();
    for (_, name, r) in list {
        digests.insert(name, r?);
    }
    Ok((digests, thetas))
}

/// Digests one session, first checking that it was made as `job` says (seed, pilot, protocol).
fn read_session(path: &Path, job: &Job, shown: &str) -> Result<Digest> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let flag = |name: &str| {
        job.args.windows(2).find_map(|w| match (&w[0], &w[1]) {
            (Arg::Lit(f), Arg::Lit(v)) if f == name => Some(v.clone()),
            _ => None,
        })
    };
    let want = [
        ("seed", flag("--seed")),
        ("pilot", Some(flag("--pilot").unwrap_or_else(|| "A".into()))),
        ("protocol", flag("--protocol")),
    ];
    let check = |meta: &BTreeMap<String, String>| {
        for (key, value) in &want {
            let Some(value) = value else { continue };
            let found = meta.get(*key).map_or("(none)", String::as_str);
            if found != value {
                return Err(MetadataMismatch {
                    key: key.to_string(),
                    found: found.to_string(),
                    expected: value.clone(),
                    command: job.command(shown, CONFIG_DIR),
                });
            }
        }
        Ok(())
    };
    // A table from part of a walk would be wrong, so a truncated session is refused rather than
    // read in part (as `inspect` and `learn-ccp` do); the message says how to mend it.
    digest(&bytes, check).map_err(|e| match e.is_truncated() {
        true => anyhow!(
            "{}: {e}; the report does not use part of a walk: rebuild the file with `ccp recover {} -o FIXED.mcap` (what was recorded) or remake it with\n  {}",
            path.display(),
            path.display(),
            job.command(shown, CONFIG_DIR)
        ),
        false => anyhow!("{}: {e}", path.display()),
    })
}
