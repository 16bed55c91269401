//! `hmas replay rerun --role agent:I --exec CMD`: a process of the user's own (an agent that
//! follows docs/protocol.md) rerun in hmas-agent's place. This module is the command's side:
//! its command line split as a shell would split a simple one, the run's id, agent and base
//! given to it, the process started, watched for an early end, and ended.
//!
//! * The command line is split into words without a shell: blanks separate words; `'…'` keeps
//!   everything literal; `"…"` keeps everything but `\"`, `\\`, `` \` `` and `\$`, which lose
//!   their backslash; a backslash outside quotes makes the next character literal. What would
//!   need a shell — an unquoted `|`, `&`, `;`, `<`, `>`, `(`, `)`, `$`, a backquote, or a `~` that
//!   starts a word — is refused, naming it: give `sh -c '…'` for a pipeline or variables.
//! * `{run}`, `{agent}` and `{base}` in any word are replaced by the run's id, the agent
//!   (from 1, as `--role agent:I`) and the base directory of run roots; a command with none
//!   of them gets `--run ID --agent I --base DIR` appended.
//! * The process runs in a process group of its own (a terminal's Ctrl-C reaches hmas, which
//!   ends the rerun and then the process), with stdin from `/dev/null`; its stdout goes to
//!   hmas's stderr (hmas's stdout is the verdict's), its stderr to hmas's stderr line by line,
//!   the last line kept for a message when the process ends too early.
//! * It is hmas's to end: when the rerun ends, the process has [`LEAVE`] to end by itself after
//!   the final state (docs/protocol.md, "The end of a run"), or none when the rerun failed; then
//!   its group gets SIGTERM, and SIGKILL after [`GRACE`]; it is always reaped.

use nix::sys::signal::{killpg, Signal};
use nix::unistd::Pid;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// How long the process has to end by itself once the rerun sent its final state.
pub const LEAVE: Duration = Duration::from_secs(2);

/// How long the process has to end after SIGTERM before SIGKILL.
pub const GRACE: Duration = Duration::from_secs(3);

/// How long a message waits for the last lines of a process that ended (its stderr's end).
const LAST_WORDS: Duration = Duration::from_millis(500);

/// The placeholders a command may hold, replaced by the run's id, the agent and the base.
pub const PLACEHOLDERS: [&str; 3] = ["{run}", "{agent}", "{base}"];

/// Why a command line cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// Nothing but blanks.
    #[error("the command is empty")]
    Empty,
    /// A quote opened and never closed.
    #[error("its {0} quote is not closed")]
    Unclosed(&'static str),
    /// A character only a shell would make sense of.
    #[error(
        "`{0}` is shell syntax, and --exec runs no shell: quote it, or give a shell yourself \
         (sh -c '… --run {{run}} --agent {{agent}} --base {{base}}')"
    )]
    Shell(char),
    /// The program is not there, or cannot be run.
    #[error("{program}: {why}")]
    Program {
        /// The program as given.
        program: String,
        /// What is wrong with it.
        why: String,
    },
}

/// A command line, split into words.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Command {
    /// The words: the program first.
    words: Vec<String>,
}

impl Command {
    /// Splits `line` into words (see the module's documentation).
    pub fn parse(line: &str) -> Result<Self, CommandError> {
        let words = split(line)?;
        if words.is_empty() {
            return Err(CommandError::Empty);
        }
        Ok(Self { words })
    }

    /// The words, the program first.
    pub fn words(&self) -> &[String] {
        &self.words
    }

    /// Whether any word holds a placeholder ([`PLACEHOLDERS`]).
    pub fn has_placeholders(&self) -> bool {
        self.words
            .iter()
            .any(|w| PLACEHOLDERS.iter().any(|p| w.contains(p)))
    }

    /// The command for agent `agent` (from 1) of run `run` under `base`: the placeholders
    /// replaced, or `--run`, `--agent` and `--base` appended when there are none.
    pub fn for_run(&self, run: &str, agent: usize, base: &Path) -> Vec<String> {
        let (agent, base) = (agent.to_string(), base.display().to_string());
        if self.has_placeholders() {
            return self
                .words
                .iter()
                .map(|w| {
                    w.replace("{run}", run)
                        .replace("{agent}", &agent)
                        .replace("{base}", &base)
                })
                .collect();
        }
        let mut words = self.words.clone();
        words.extend(["--run".into(), run.into(), "--agent".into(), agent]);
        words.extend(["--base".into(), base]);
        words
    }

    /// Whether the program can be started: a path (with a `/`) that is an executable file, or
    /// a name found so in `PATH`. Said before any run is made, so that a mistyped command
    /// leaves nothing behind.
    pub fn check(&self) -> Result<PathBuf, CommandError> {
        let program = &self.words[0];
        let refuse = |why: String| CommandError::Program {
            program: program.clone(),
            why,
        };
        if program.contains('/') {
            let path = PathBuf::from(program);
            return executable(&path).map(|()| path).map_err(refuse);
        }
        let path = std::env::var_os("PATH").unwrap_or_default();
        std::env::split_paths(&path)
            .map(|dir| dir.join(program))
            .find(|p| executable(p).is_ok())
            .ok_or_else(|| refuse("no such program in PATH".into()))
    }

    /// Starts the command for agent `agent` (from 1) of run `run` under `base`.
    pub fn start(&self, run: &str, agent: usize, base: &Path) -> Result<Started, String> {
        let words = self.for_run(run, agent, base);
        let mut c = std::process::Command::new(&words[0]);
        c.args(&words[1..]);
        c.stdin(Stdio::null()).stderr(Stdio::piped());
        // Its stdout to hmas's stderr: hmas's stdout is the verdict's alone.
        match std::io::stderr().as_fd().try_clone_to_owned() {
            Ok(fd) => c.stdout(Stdio::from(fd)),
            Err(_) => c.stdout(Stdio::null()),
        };
        c.process_group(0);
        let mut child = c
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", words[0]))?;
        let tail = Arc::new(Tail::default());
        if let Some(stderr) = child.stderr.take() {
            let tail = Arc::clone(&tail);
            std::thread::spawn(move || tail.read(stderr));
        } else {
            tail.close();
        }
        Ok(Started {
            pid: child.id(),
            child: Mutex::new(child),
            status: Mutex::new(None),
            tail,
        })
    }
}

/// Whether `path` is a file some execute bit allows to run; why not.
fn executable(path: &Path) -> Result<(), String> {
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("is no file".into());
    }
    if meta.permissions().mode() & 0o111 == 0 {
        return Err("is not executable (chmod +x, or name its interpreter first)".into());
    }
    Ok(())
}

/// The words of `line`, split as a shell splits a simple command.
fn split(line: &str) -> Result<Vec<String>, CommandError> {
    let mut words = Vec::new();
    let mut word: Option<String> = None;
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        match c {
            ' ' | '\t' | '\n' => words.extend(word.take()),
            '\'' => {
                let w = word.get_or_insert_with(String::new);
                loop {
                    match chars.next() {
                        Some('\'') => break,
                        Some(c) => w.push(c),
                        None => return Err(CommandError::Unclosed("single")),
                    }
                }
            }
            '"' => {
                let w = word.get_or_insert_with(String::new);
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => match chars.next() {
                            Some(c @ ('"' | '\\' | '`' | '$')) => w.push(c),
                            Some('\n') => {}
                            Some(c) => {
                                w.push('\\');
                                w.push(c);
                            }
                            None => return Err(CommandError::Unclosed("double")),
                        },
                        Some(c) => w.push(c),
                        None => return Err(CommandError::Unclosed("double")),
                    }
                }
            }
            '\\' => match chars.next() {
                Some('\n') => {}
                Some(c) => word.get_or_insert_with(String::new).push(c),
                None => word.get_or_insert_with(String::new).push('\\'),
            },
            '|' | '&' | ';' | '<' | '>' | '(' | ')' | '$' | '`' => {
                return Err(CommandError::Shell(c))
            }
            '~' if word.is_none() => return Err(CommandError::Shell(c)),
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    words.extend(word);
    Ok(words)
}

/// A process's stderr, passed on to hmas's and its last line kept.
#[derive(Default)]
struct Tail {
    state: Mutex<TailState>,
    closed: Condvar,
}

#[derive(Default)]
struct TailState {
    /// The last line that was not blank.
    last: Option<String>,
    /// Whether the stream ended.
    eof: bool,
}

impl Tail {
    /// Reads `from` to its end, each line written to hmas's stderr as it comes.
    fn read(&self, from: impl std::io::Read) {
        let mut from = BufReader::new(from);
        let mut line = Vec::new();
        loop {
            line.clear();
            match from.read_until(b'\n', &mut line) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    // Lost if hmas's stderr is gone; the line is still kept.
                    let _ = std::io::stderr().lock().write_all(&line);
                    let text = String::from_utf8_lossy(&line);
                    let text = text.trim();
                    if !text.is_empty() {
                        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
                        s.last = Some(text.to_owned());
                    }
                }
            }
        }
        self.close();
    }

    fn close(&self) {
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        s.eof = true;
        self.closed.notify_all();
    }

    /// The last line, once the stream ended or `within` passed.
    fn last(&self, within: Duration) -> Option<String> {
        let s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let (s, _) = self
            .closed
            .wait_timeout_while(s, within, |s| !s.eof)
            .unwrap_or_else(|p| p.into_inner());
        s.last.clone()
    }
}

/// The command's process, running (or ended, not yet reaped); ended and reaped on drop.
pub struct Started {
    pid: u32,
    child: Mutex<Child>,
    /// How it ended, once it has.
    status: Mutex<Option<ExitStatus>>,
    tail: Arc<Tail>,
}

/// How the command's process ended, in words for a message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ended {
    /// Its pid.
    pub pid: u32,
    /// `exited with code 1`, `was killed by SIGKILL`.
    pub how: String,
    /// Its last line on stderr.
    pub words: Option<String>,
}

impl Started {
    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// How it ended, if it has (it is reaped then).
    pub fn ended(&self) -> Option<Ended> {
        let status = self.status()?;
        Some(Ended {
            pid: self.pid,
            how: describe(&status),
            words: self.tail.last(LAST_WORDS),
        })
    }

    /// Its exit status, if it has ended.
    fn status(&self) -> Option<ExitStatus> {
        let mut status = self.status.lock().unwrap_or_else(|p| p.into_inner());
        if status.is_none() {
            let mut child = self.child.lock().unwrap_or_else(|p| p.into_inner());
            *status = child.try_wait().ok().flatten();
        }
        *status
    }

    /// Ends it: `leave` to end by itself, then SIGTERM to its group, then SIGKILL after
    /// [`GRACE`]; reaps it. What is left of its group after it (a child of its own it did not
    /// end) gets the same.
    pub fn end(&self, leave: Duration) {
        let wait = |within: Duration| {
            let until = Instant::now() + within;
            while self.status().is_none() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            self.status().is_some()
        };
        let group = Pid::from_raw(self.pid as i32);
        let signal = |sig| {
            let _ = killpg(group, sig);
        };
        if !wait(leave) {
            signal(Signal::SIGTERM);
            // A stopped process acts on SIGTERM only once it runs again.
            signal(Signal::SIGCONT);
            if !wait(GRACE) {
                signal(Signal::SIGKILL);
                let mut child = self.child.lock().unwrap_or_else(|p| p.into_inner());
                let reaped = child.wait().ok();
                *self.status.lock().unwrap_or_else(|p| p.into_inner()) = reaped;
            }
        }
        // The group outlives its leader while a member lives (the pid is not reused then).
        if killpg(group, None).is_ok() {
            signal(Signal::SIGTERM);
            let until = Instant::now() + GRACE;
            while killpg(group, None).is_ok() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            signal(Signal::SIGKILL);
        }
    }
}

impl Drop for Started {
    fn drop(&mut self) {
        self.end(Duration::ZERO);
    }
}

/// A process's end in words: `exited with code 1`, `was killed by SIGKILL`.
fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!(
            "was killed by {}",
            Signal::try_from(s).map_or_else(|_| format!("signal {s}"), |s| s.as_str().to_owned())
        ),
        _ => "ended".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(line: &str) -> Vec<String> {
        Command::parse(line).unwrap().words
    }

    #[test]
    fn a_command_line_splits_as_a_shell_splits_a_simple_one() {
        assert_eq!(words("  a  b\tc "), ["a", "b", "c"]);
        assert_eq!(words("a 'b c' \"d e\""), ["a", "b c", "d e"]);
        assert_eq!(words(r#"a "x\"y\\z\n" 'q\r'"#), ["a", r#"x"y\z\n"#, r"q\r"]);
        assert_eq!(words(r"a b\ c \|"), ["a", "b c", "|"]);
        assert_eq!(words("a '' \"\""), ["a", "", ""]);
        assert_eq!(words("p --x='1 2'y"), ["p", "--x=1 2y"]);
        assert_eq!(words("a '$HOME|;' \"~\" b~"), ["a", "$HOME|;", "~", "b~"]);
    }

    #[test]
    fn what_needs_a_shell_or_is_unfinished_is_refused() {
        assert_eq!(Command::parse("  "), Err(CommandError::Empty));
        assert_eq!(
            Command::parse("a 'b"),
            Err(CommandError::Unclosed("single"))
        );
        assert_eq!(
            Command::parse("a \"b"),
            Err(CommandError::Unclosed("double"))
        );
        for (line, c) in [("a | b", '|'), ("a > f", '>'), ("a $X", '$'), ("~/a", '~')] {
            let e = Command::parse(line).unwrap_err();
            assert_eq!(e, CommandError::Shell(c), "{line}");
            assert!(e.to_string().contains("sh -c"), "{e}");
        }
    }

    #[test]
    fn the_run_is_appended_or_put_in_the_placeholders() {
        let base = Path::new("/tmp/my base");
        let c = Command::parse("agent --max-speed 0.5").unwrap();
        assert!(!c.has_placeholders());
        assert_eq!(
            c.for_run("12-ab", 2, base),
            [
                "agent",
                "--max-speed",
                "0.5",
                "--run",
                "12-ab",
                "--agent",
                "2",
                "--base",
                "/tmp/my base"
            ]
        );
        let c = Command::parse("sh -c 'exec a -r {run} -i {agent}' -- {base}").unwrap();
        assert!(c.has_placeholders());
        assert_eq!(
            c.for_run("12-ab", 3, base),
            ["sh", "-c", "exec a -r 12-ab -i 3", "--", "/tmp/my base"]
        );
    }

    #[test]
    fn a_missing_or_unrunnable_program_is_named() {
        let e = Command::parse("/nonexistent/agent --x").unwrap().check();
        let e = e.unwrap_err().to_string();
        assert!(e.starts_with("/nonexistent/agent: "), "{e}");
        let e = Command::parse("no-such-program-of-hmas").unwrap().check();
        assert!(e.unwrap_err().to_string().contains("PATH"));
        assert!(Command::parse("sh -c true").unwrap().check().is_ok());
        let plain = std::env::temp_dir().join(format!("hmas-exec-plain-{}", std::process::id()));
        std::fs::write(&plain, "#!/bin/sh\n").unwrap();
        std::fs::set_permissions(&plain, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Command::parse(plain.to_str().unwrap()).unwrap().check();
        std::fs::remove_file(&plain).unwrap();
        assert!(e.unwrap_err().to_string().contains("not executable"));
    }

    #[test]
    fn a_process_is_watched_to_its_end_with_its_last_words() {
        let c = Command::parse("sh -c 'echo one >&2; echo two >&2; exit 3' {run}").unwrap();
        let p = c.start("r", 1, Path::new("/tmp")).unwrap();
        let until = Instant::now() + Duration::from_secs(10);
        let ended = loop {
            if let Some(e) = p.ended() {
                break e;
            }
            assert!(Instant::now() < until, "sh never ended");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(ended.how, "exited with code 3");
        assert_eq!(ended.words.as_deref(), Some("two"));
    }

    #[test]
    fn a_process_that_stays_is_ended_with_its_group() {
        // A child of its own, in its group, that would outlive it.
        let c = Command::parse("sh -c 'sleep 60 & sleep 60' {run}").unwrap();
        let p = c.start("r", 1, Path::new("/tmp")).unwrap();
        let group = Pid::from_raw(p.pid() as i32);
        std::thread::sleep(Duration::from_millis(100));
        let start = Instant::now();
        p.end(Duration::ZERO);
        assert!(start.elapsed() < GRACE + Duration::from_secs(1));
        assert!(p.ended().is_some_and(|e| e.how == "was killed by SIGTERM"));
        assert!(killpg(group, None).is_err(), "the group is gone");
    }
}
