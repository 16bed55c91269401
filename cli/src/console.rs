//! The terminal of `hmas replay play`: keys in (space pauses and plays on, s steps one tick
//! while paused, ← and → seek a simulated second back and forward, q quits) and a progress line out, each only where there is a terminal, so a play in
//! a pipe or a test is quiet. The keys need the terminal to hand over each byte as it is typed
//! without echoing it: non-canonical mode through termios (nix), with ISIG left on, so that
//! Ctrl-C stays SIGINT and stops the run the way it stops `hmas run` (the recording
//! finished, 130). The terminal's settings come back when the play ends.

use hmas_replay::play::{Console, Key, Progress};
use indicatif::{ProgressBar, ProgressStyle};
use nix::sys::termios::{self, LocalFlags, SetArg, SpecialCharacterIndices, Termios};
use std::io::{IsTerminal, Read};
use std::sync::mpsc;

/// The keys of `bytes` as a terminal sends them (→ is `ESC [ C`, ← `ESC [ D`); other bytes
/// are ignored.
fn keys(bytes: &[u8]) -> Vec<Key> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let arrow = match bytes[i..] {
            [0x1b, b'[', b'C', ..] => Some(Key::Forward),
            [0x1b, b'[', b'D', ..] => Some(Key::Back),
            _ => None,
        };
        if let Some(key) = arrow {
            out.push(key);
            i += 3;
            continue;
        }
        match bytes[i] {
            b' ' => out.push(Key::Pause),
            b's' | b'S' => out.push(Key::Step),
            b'q' | b'Q' => out.push(Key::Quit),
            _ => {}
        }
        i += 1;
    }
    out
}

/// Standard input in non-canonical mode without echo, until dropped.
struct Cbreak {
    saved: Termios,
}

impl Cbreak {
    /// Sets it, if standard input is a terminal that lets it.
    fn set() -> Option<Self> {
        let stdin = std::io::stdin();
        if !stdin.is_terminal() {
            return None;
        }
        let saved = termios::tcgetattr(&stdin).ok()?;
        let mut raw = saved.clone();
        raw.local_flags
            .remove(LocalFlags::ICANON | LocalFlags::ECHO);
        raw.control_chars[SpecialCharacterIndices::VMIN as usize] = 1;
        raw.control_chars[SpecialCharacterIndices::VTIME as usize] = 0;
        termios::tcsetattr(&stdin, SetArg::TCSANOW, &raw).ok()?;
        Some(Self { saved })
    }
}

impl Drop for Cbreak {
    fn drop(&mut self) {
        let _ = termios::tcsetattr(std::io::stdin(), SetArg::TCSANOW, &self.saved);
    }
}

/// The play's terminal: keys when standard input is one, the progress line when standard
/// error is one.
pub struct Terminal {
    keys: Option<mpsc::Receiver<Key>>,
    bar: Option<ProgressBar>,
    _cbreak: Option<Cbreak>,
}

impl Terminal {
    /// Takes the terminal, as far as there is one.
    pub fn open() -> Self {
        let cbreak = Cbreak::set();
        let keys = cbreak.as_ref().map(|_| {
            let (tx, rx) = mpsc::channel();
            // Reads until the process ends (a read on a terminal cannot be cancelled).
            std::thread::spawn(move || {
                let mut buf = [0u8; 16];
                while let Ok(n @ 1..) = std::io::stdin().lock().read(&mut buf) {
                    if keys(&buf[..n]).into_iter().any(|k| tx.send(k).is_err()) {
                        break;
                    }
                }
            });
            rx
        });
        let bar = std::io::stderr().is_terminal().then(|| {
            let style = ProgressStyle::with_template("{msg} [{wide_bar}] {pos}/{len}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
            ProgressBar::new(0).with_style(style)
        });
        Self {
            keys,
            bar,
            _cbreak: cbreak,
        }
    }
}

impl Console for Terminal {
    fn key(&mut self) -> Option<Key> {
        self.keys.as_ref()?.try_recv().ok()
    }

    fn progress(&mut self, p: &Progress) {
        let Some(bar) = &self.bar else {
            return;
        };
        let what = if p.paused {
            "paused (space, s, ←/→, q)"
        } else {
            "playing (space, ←/→, q)"
        };
        let pass = if p.pass > 0 {
            format!(", pass {}", p.pass + 1)
        } else {
            String::new()
        };
        bar.set_length(p.total);
        bar.set_position(p.done);
        bar.set_message(format!("{what} t = {:.3} s, tick {}{pass}", p.t, p.tick));
    }

    fn finish(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_as_a_terminal_sends_them() {
        assert_eq!(
            keys(b" s\x1b[Cx\x1b[Dq"),
            [Key::Pause, Key::Step, Key::Forward, Key::Back, Key::Quit]
        );
        assert_eq!(keys(b"\x1b[A"), [], "↑ is no key of the play");
    }
}
