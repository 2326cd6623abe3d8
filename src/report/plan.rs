//! The experiments of the report: which files a sessions folder holds, and the `ccp` command
//! that makes each of them. One catalogue serves three readers: `ccp report` runs it (without
//! `--from`), a missing file is reported with its command, and `make reproduce` writes the same
//! commands as file targets (a test compares the two).
//!
//! # Naming (S is the seed, P the pilot)
//!
//! | file | what | command (abridged) |
//! |---|---|---|
//! | `knee-dmp-sS.mcap` | DMP-HIL on `paper-sine` | `run --config paper.ron --controller dmp --protocol paper-sine` |
//! | `knee-ccp-sS.mcap` | CCP, the paper's coupling, hand-set Θ | `run --config paper.ron --controller ccp` |
//! | `knee-ccp-lag-sS.mcap` | CCP, lag-matched coupling, hand-set Θ | `run --config knee-lag-matched.ron` |
//! | `knee-feedback-sS.mcap` | follow the inclinometer | `run --config paper.ron --controller feedback` |
//! | `knee-learn-sS.mcap`, `knee-learn-sS.theta.ron` | online learning (Fig. 3, 4) | `run --config knee-learn.ron --learn --params-out` |
//! | `knee-learned-sS.mcap` | CCP with the online-learned Θ | `run --config knee-lag-matched.ron --params` |
//! | `knee-walk-sS.mcap` | a walk recorded without coupling | `run --config knee-learn.ron --protocol learning:40` |
//! | `knee-replay-sS.theta.ron` | Θ learned by replaying it | `learn-ccp --mode replay --cycles 16 --iterations 15` |
//! | `knee-replayed-sS.mcap` | CCP with the replay-learned Θ | as `knee-learned` |
//! | `knee-irregular-C-sS.mcap` | the six irregular cycles (Fig. 6), C one of the above controllers | `--protocol irregular` |
//! | `hualex-learn-P-sS.mcap`, `hualex-learn-P-sS.theta.ron` | online learning on the exoskeleton, A from Θ = 0, B from A's Θ, C from B's (Fig. 8, Table IV) | `run --config hualex-learn.ron --learn --pilot P` |
//! | `hualex-before-P-sS.mcap`, `hualex-after-P-sS.mcap` | the evaluation walk with the previous pilot's and with P's own Θ (Table V, Fig. 9), P = B, C | `run --config hualex-learn.ron --params --protocol walk:…` |
//! | `hualex-dmp-P-sS.mcap`, `hualex-feedback-P-sS.mcap` | the same walk under DMP-HIL and feedback | `run --config paper.ron --bus sim:hualex --controller …` |
//! | `hualex-learn-alone-P-sS.mcap`, `hualex-learn-alone-P-sS.theta.ron` | P = B, C learning alone, 130 cycles from Θ = 0 as A did: the plateau the transfer is judged against (Fig. 8) | `run --config hualex-learn.ron --learn --pilot P` |
//! | `hualex-alone-P-sS.mcap` | the evaluation walk with that Θ (Table V) | as `hualex-after` |
//!
//! `--quick` shortens the learning (knee `learning:30`, a 10-cycle recording replayed over 6
//! cycles for 4 iterations; exoskeleton 15 cycles for A and 10 for B and C) and the evaluation
//! walk (6 cycles), with seed 1 only.

/// The run configurations the commands use, shipped in `data/config/` (embedded, so that
/// `ccp report` works from any folder: it writes them into `sessions/config/`).
pub const CONFIGS: &[(&str, &str)] = &[
    ("paper.ron", include_str!("../../data/config/paper.ron")),
    (
        "knee-lag-matched.ron",
        include_str!("../../data/config/knee-lag-matched.ron"),
    ),
    (
        "knee-learn.ron",
        include_str!("../../data/config/knee-learn.ron"),
    ),
    (
        "hualex-learn.ron",
        include_str!("../../data/config/hualex-learn.ron"),
    ),
];

/// The knee's single-DOF test (Sec. III-A3): 11 cycles, pattern changes at cycles 5 and 9.
pub const PAPER_SINE: &str = "paper-sine";
/// The evaluation walk on the exoskeleton (Fig. 9: "a total of 11-s walking"): about 11 s with
/// two speed changes.
pub const EVAL_WALK: &str = "walk:free*4,fast*4,free*3";
/// The pilots of Sec. III-B2, in the order they learn.
pub const PILOTS: [&str; 3] = ["A", "B", "C"];

/// One word of a command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Arg {
    /// As it is.
    Lit(String),
    /// A file of the sessions folder.
    File(String),
    /// A shipped configuration (`data/config/<name>`).
    Config(&'static str),
}

/// One stage run: the files it makes from the files it needs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    /// What it makes (files of the sessions folder); the first is the session or Θ file.
    pub outputs: Vec<String>,
    /// Files of the sessions folder it reads.
    pub inputs: Vec<String>,
    /// The arguments after `ccp`.
    pub args: Vec<Arg>,
}

impl Job {
    /// The command line with sessions-folder files under `dir` and configurations under
    /// `config_dir`, as a user would type it.
    pub fn command(&self, dir: &str, config_dir: &str) -> String {
        let words: Vec<String> = self
            .args
            .iter()
            .map(|a| match a {
                Arg::Lit(s) => quote(s),
                Arg::File(f) => quote(&join(dir, f)),
                Arg::Config(c) => quote(&join(config_dir, c)),
            })
            .collect();
        format!("ccp {}", words.join(" "))
    }

    /// Whether a nonzero exit code 1 (the run ended in the safe state) is a result: for `run`.
    pub fn safe_stop_is_a_result(&self) -> bool {
        matches!(self.args.first(), Some(Arg::Lit(s)) if s == "run")
    }
}

fn join(dir: &str, file: &str) -> String {
    if dir.is_empty() || dir == "." {
        file.to_string()
    } else {
        format!("{}/{file}", dir.trim_end_matches('/'))
    }
}

/// Shell quoting for words with characters a shell would interpret.
fn quote(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_./:=@,".contains(c))
    {
        s.to_string()
    } else {
        format!("'{s}'")
    }
}

/// Which experiments: the seeds, and whether they are the short `--quick` ones.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    /// Seeds 1..=N.
    pub seeds: Vec<u64>,
    /// Shorter learning and evaluation walks.
    pub quick: bool,
}

/// A knee controller of the tables: id (file name part), label, and how `run` selects it.
pub struct KneeController {
    /// In file names: `knee-<id>-sS.mcap`.
    pub id: &'static str,
    /// In tables.
    pub label: &'static str,
}

/// The knee rows of Table III and Fig. 6, in table order.
pub const KNEE_CONTROLLERS: [KneeController; 6] = [
    KneeController {
        id: "dmp",
        label: "DMP-HIL",
    },
    KneeController {
        id: "feedback",
        label: "feedback",
    },
    KneeController {
        id: "ccp",
        label: "CCP, paper's coupling, hand-set Θ",
    },
    KneeController {
        id: "ccp-lag",
        label: "CCP, lag-matched, hand-set Θ",
    },
    KneeController {
        id: "learned",
        label: "CCP, lag-matched, Θ learned online",
    },
    KneeController {
        id: "replayed",
        label: "CCP, lag-matched, Θ learned by replay",
    },
];

fn lit(words: &[&str]) -> Vec<Arg> {
    words.iter().map(|w| Arg::Lit(w.to_string())).collect()
}

/// How the experiments' sessions are written: protobuf messages in LZ4 chunks. The report
/// reads the same records from them, bit for bit, as from JSON or from zstd chunks
/// (`session::proto`; tests/cli/encoding.rs), so its tables, figures and results.json are the
/// same; writing and reading them takes about half the CPU (docs/performance.md,
/// "make reproduce"). The Makefile's `SESSION_FORMAT` is the same words.
pub const SESSION_FORMAT: [&str; 4] = ["--encoding", "protobuf", "--compression", "lz4"];

/// The session format, the seed and the output of a `run` job.
fn seed_args(s: u64, out: &str) -> Vec<Arg> {
    let mut args = lit(&SESSION_FORMAT);
    args.extend([
        Arg::Lit("--seed".into()),
        Arg::Lit(s.to_string()),
        Arg::Lit("-o".into()),
        Arg::File(out.into()),
    ]);
    args
}

impl Plan {
    /// The experiments in an order that runs (every job after the jobs making its inputs).
    pub fn jobs(&self) -> Vec<Job> {
        let mut jobs = Vec::new();
        for &s in &self.seeds {
            jobs.extend(self.knee_jobs(s));
        }
        for &s in &self.seeds {
            jobs.extend(self.hualex_jobs(s));
        }
        jobs
    }

    /// The file name of knee controller `id` on `protocol` (`paper-sine` or `irregular`).
    pub fn knee_session(id: &str, irregular: bool, seed: u64) -> String {
        match irregular {
            false => format!("knee-{id}-s{seed}.mcap"),
            true => format!("knee-irregular-{id}-s{seed}.mcap"),
        }
    }

    /// The online-learning session of the knee and its Θ file.
    pub fn knee_learn(seed: u64) -> (String, String) {
        (
            format!("knee-learn-s{seed}.mcap"),
            format!("knee-learn-s{seed}.theta.ron"),
        )
    }

    /// The replay-learned Θ file.
    pub fn knee_replay_theta(seed: u64) -> String {
        format!("knee-replay-s{seed}.theta.ron")
    }

    /// The exoskeleton learning session of pilot `p` and its Θ file.
    pub fn hualex_learn(p: &str, seed: u64) -> (String, String) {
        (
            format!("hualex-learn-{p}-s{seed}.mcap"),
            format!("hualex-learn-{p}-s{seed}.theta.ron"),
        )
    }

    /// Pilot `p` learning alone from Θ = 0 (as A does): its session and Θ file.
    pub fn hualex_alone(p: &str, seed: u64) -> (String, String) {
        (
            format!("hualex-learn-alone-{p}-s{seed}.mcap"),
            format!("hualex-learn-alone-{p}-s{seed}.theta.ron"),
        )
    }

    /// An evaluation-walk session: `what` is `before`, `after`, `alone`, `dmp` or `feedback`.
    pub fn hualex_eval(what: &str, p: &str, seed: u64) -> String {
        format!("hualex-{what}-{p}-s{seed}.mcap")
    }

    fn knee_jobs(&self, s: u64) -> Vec<Job> {
        let (learn, learn_theta) = Self::knee_learn(s);
        let walk = format!("knee-walk-s{s}.mcap");
        let replay = Self::knee_replay_theta(s);
        let mut jobs = Vec::new();
        let mut learn_args = lit(&["run", "--config"]);
        learn_args.push(Arg::Config("knee-learn.ron"));
        learn_args.extend(lit(&["--learn"]));
        if self.quick {
            learn_args.extend(lit(&["--protocol", "learning:30"]));
        }
        learn_args.extend(lit(&["--params-out"]));
        learn_args.push(Arg::File(learn_theta.clone()));
        learn_args.extend(seed_args(s, &learn));
        jobs.push(Job {
            outputs: vec![learn.clone(), learn_theta.clone()],
            inputs: vec![],
            args: learn_args,
        });
        let mut walk_args = lit(&["run", "--config"]);
        walk_args.push(Arg::Config("knee-learn.ron"));
        let record = if self.quick {
            "learning:10"
        } else {
            "learning:40"
        };
        walk_args.extend(lit(&["--protocol", record]));
        walk_args.extend(seed_args(s, &walk));
        jobs.push(Job {
            outputs: vec![walk.clone()],
            inputs: vec![],
            args: walk_args,
        });
        let (cycles, iterations) = if self.quick { ("6", "4") } else { ("16", "15") };
        let mut replay_args = lit(&["learn-ccp"]);
        replay_args.push(Arg::File(walk.clone()));
        replay_args.extend(lit(&[
            "--mode",
            "replay",
            "--cycles",
            cycles,
            "--iterations",
            iterations,
            "--seed",
            &s.to_string(),
            "-o",
        ]));
        replay_args.push(Arg::File(replay.clone()));
        jobs.push(Job {
            outputs: vec![replay.clone()],
            inputs: vec![walk],
            args: replay_args,
        });
        for irregular in [false, true] {
            for c in &KNEE_CONTROLLERS {
                jobs.push(self.knee_controller_job(c.id, irregular, s));
            }
        }
        jobs
    }

    fn knee_controller_job(&self, id: &str, irregular: bool, s: u64) -> Job {
        let out = Self::knee_session(id, irregular, s);
        let mut args = lit(&["run"]);
        let mut inputs = Vec::new();
        match id {
            "dmp" | "ccp" | "feedback" => {
                args.push(Arg::Lit("--config".into()));
                args.push(Arg::Config("paper.ron"));
                args.extend(lit(&["--controller", id]));
            }
            _ => {
                args.push(Arg::Lit("--config".into()));
                args.push(Arg::Config("knee-lag-matched.ron"));
            }
        }
        let theta = match id {
            "learned" => Some(Self::knee_learn(s).1),
            "replayed" => Some(Self::knee_replay_theta(s)),
            _ => None,
        };
        if let Some(t) = theta {
            args.push(Arg::Lit("--params".into()));
            args.push(Arg::File(t.clone()));
            inputs.push(t);
        }
        let protocol = if irregular { "irregular" } else { PAPER_SINE };
        args.extend(lit(&["--protocol", protocol]));
        args.extend(seed_args(s, &out));
        Job {
            outputs: vec![out],
            inputs,
            args,
        }
    }

    fn hualex_jobs(&self, s: u64) -> Vec<Job> {
        let mut jobs = Vec::new();
        let mut previous: Option<String> = None;
        for p in PILOTS {
            let (session, theta) = Self::hualex_learn(p, s);
            let mut args = lit(&["run", "--config"]);
            args.push(Arg::Config("hualex-learn.ron"));
            args.extend(lit(&["--learn", "--pilot", p]));
            let mut inputs = Vec::new();
            if let Some(prev) = &previous {
                args.push(Arg::Lit("--params".into()));
                args.push(Arg::File(prev.clone()));
                inputs.push(prev.clone());
            }
            let cycles = match (self.quick, previous.is_some()) {
                (true, false) => Some("15"),
                (true, true) => Some("10"),
                (false, false) => None,
                // Sec. III-B3: B and C converge in fewer than 50 cycles from the previous Θ.
                (false, true) => Some("50"),
            };
            if let Some(n) = cycles {
                args.extend(lit(&["--cycles", n]));
            }
            args.push(Arg::Lit("--params-out".into()));
            args.push(Arg::File(theta.clone()));
            args.extend(seed_args(s, &session));
            jobs.push(Job {
                outputs: vec![session, theta.clone()],
                inputs,
                args,
            });
            if let Some(prev) = &previous {
                // The same pilot learning alone from Θ = 0 for as long as A: what the
                // transfer saves (Fig. 8).
                let (alone, alone_theta) = Self::hualex_alone(p, s);
                let mut args = lit(&["run", "--config"]);
                args.push(Arg::Config("hualex-learn.ron"));
                args.extend(lit(&["--learn", "--pilot", p]));
                if self.quick {
                    args.extend(lit(&["--cycles", "15"]));
                }
                args.push(Arg::Lit("--params-out".into()));
                args.push(Arg::File(alone_theta.clone()));
                args.extend(seed_args(s, &alone));
                jobs.push(Job {
                    outputs: vec![alone, alone_theta.clone()],
                    inputs: Vec::new(),
                    args,
                });
                jobs.push(self.hualex_eval_job("before", p, Some(prev), s));
                jobs.push(self.hualex_eval_job("after", p, Some(&theta), s));
                jobs.push(self.hualex_eval_job("alone", p, Some(&alone_theta), s));
                jobs.push(self.hualex_eval_job("dmp", p, None, s));
                jobs.push(self.hualex_eval_job("feedback", p, None, s));
            }
            previous = Some(theta);
        }
        jobs
    }

    fn hualex_eval_job(&self, what: &str, p: &str, theta: Option<&String>, s: u64) -> Job {
        let out = Self::hualex_eval(what, p, s);
        let mut args = lit(&["run"]);
        let mut inputs = Vec::new();
        match theta {
            Some(t) => {
                args.push(Arg::Lit("--config".into()));
                args.push(Arg::Config("hualex-learn.ron"));
                args.push(Arg::Lit("--params".into()));
                args.push(Arg::File(t.clone()));
                inputs.push(t.clone());
            }
            None => {
                args.push(Arg::Lit("--config".into()));
                args.push(Arg::Config("paper.ron"));
                args.extend(lit(&["--bus", "sim:hualex", "--controller", what]));
            }
        }
        args.extend(lit(&["--pilot", p, "--protocol", EVAL_WALK]));
        if self.quick {
            args.extend(lit(&["--cycles", "6"]));
        }
        args.extend(seed_args(s, &out));
        Job {
            outputs: vec![out],
            inputs,
            args,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_input_is_made_by_an_earlier_job_and_every_output_once() {
        for quick in [false, true] {
            let plan = Plan {
                seeds: vec![1, 2],
                quick,
            };
            let mut made = std::collections::BTreeSet::new();
            for job in plan.jobs() {
                for i in &job.inputs {
                    assert!(made.contains(i), "{i} is needed before it is made");
                }
                for o in &job.outputs {
                    assert!(made.insert(o.clone()), "{o} is made twice");
                }
            }
        }
    }

    #[test]
    fn commands_read_as_typed() {
        let plan = Plan {
            seeds: vec![3],
            quick: false,
        };
        let jobs = plan.jobs();
        let replay = jobs
            .iter()
            .find(|j| j.outputs[0] == "knee-replay-s3.theta.ron")
            .unwrap();
        assert_eq!(
            replay.command("out", "data/config"),
            "ccp learn-ccp out/knee-walk-s3.mcap --mode replay --cycles 16 --iterations 15 --seed 3 -o out/knee-replay-s3.theta.ron"
        );
        let walk = jobs
            .iter()
            .find(|j| j.outputs[0] == "hualex-dmp-B-s3.mcap")
            .unwrap();
        assert!(walk
            .command(".", "data/config")
            .ends_with("--protocol 'walk:free*4,fast*4,free*3' --encoding protobuf --compression lz4 --seed 3 -o hualex-dmp-B-s3.mcap"));
    }
}
