//! The wait strategy and placement a run takes when its caller gives none (`hmas run` without
//! `--wait` or `--cpus`): the fastest that `hmas bench --sweep` measured for that many agents,
//! BENCHMARKS.md "The sweep" (2 vCPUs, lockstep, loop p50, N = 1, 4, 16, 64), rather than the
//! slowest (`block`, unpinned: 10x slower than `yield`, spread, at N = 4). A run of another
//! size takes the row of the nearest measured N; a machine of another CPU count gets the same
//! choice, said to be measured on 2 CPUs.

use crate::Placement;
use hmas_runtime::wait::WaitStrategy;

/// The N that the sweep measured.
const MEASURED: [usize; 4] = [1, 4, 16, 64];

/// How many CPUs the sweep's machine had.
const MEASURED_CPUS: usize = 2;

/// The placement with the lowest loop p50 for `wait` at each measured N (BENCHMARKS.md, "The
/// sweep"). `yield` is the fastest wait for every placement and every N, so a run given no
/// wait takes it.
fn fastest_placement(wait: WaitStrategy, measured: usize) -> Placement {
    let zero = || Placement::List(vec![0]);
    match (wait, measured) {
        // 15.6, 41.1, 126.3 µs on CPU 0 alone: one CPU spares the cross-core wake-ups; at 64
        // that CPU is the bottleneck (spread 651 µs).
        (WaitStrategy::Block, 1..=16) => zero(),
        (WaitStrategy::Block, _) => Placement::Spread,
        // 36.4 µs split at N = 1; spread at 4 and 16; unpinned at 64.
        (WaitStrategy::SpinThenBlock { .. }, 1) => Placement::Split,
        (WaitStrategy::SpinThenBlock { .. }, 64..) => Placement::Unpinned,
        // yield: spread at every N (2.9, 8.6 with p99 12.4, 30.1, 214.5 µs); spin: every
        // placement a disaster with more processes than CPUs, spread the least at N >= 4.
        _ => Placement::Spread,
    }
}

/// The measured N nearest to `agents` (on a log scale).
fn nearest_measured(agents: usize) -> usize {
    let log = |n: usize| (n.max(1) as f64).ln();
    MEASURED
        .into_iter()
        .min_by(|a, b| {
            let d = |m: usize| (log(m) - log(agents)).abs();
            d(*a).total_cmp(&d(*b))
        })
        .unwrap_or(4)
}

/// What a run of `agents` agent processes (the sweep runs one per agent, so hosts of several
/// count as one each) in `processes` processes on `cpus` CPUs takes for what it was not given
/// (`wait`, `placement`), and a sentence saying so and why.
pub fn choose(
    wait: Option<WaitStrategy>,
    placement: Option<Placement>,
    agents: usize,
    processes: usize,
    cpus: usize,
) -> (WaitStrategy, Placement, Option<String>) {
    let measured = nearest_measured(agents);
    let chose_wait = wait.is_none();
    let wait = wait.unwrap_or(WaitStrategy::Yield);
    let chose_cpus = placement.is_none();
    let placement = placement.unwrap_or_else(|| fastest_placement(wait, measured));
    let chosen = match (chose_wait, chose_cpus) {
        (false, false) => return (wait, placement, None),
        (true, true) => format!("--wait {wait} --cpus {placement}"),
        (true, false) => format!("--wait {wait}"),
        (false, true) => format!("--cpus {placement}"),
    };
    let machine = if cpus == MEASURED_CPUS {
        String::new()
    } else {
        format!("; measured on {MEASURED_CPUS} CPUs, this machine has {cpus}")
    };
    let why = format!(
        "chose {chosen} for {processes} processes on {cpus} CPUs: the fastest `hmas bench \
         --sweep` measured for N = {measured} (BENCHMARKS.md, \"The sweep\"{machine}); give \
         --wait and --cpus to choose yourself"
    );
    (wait, placement, Some(why))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_not_given_is_the_fastest_measured() {
        let (w, p, why) = choose(None, None, 4, 7, 2);
        assert_eq!((w, p), (WaitStrategy::Yield, Placement::Spread));
        let why = why.unwrap();
        assert!(why.contains("--wait yield --cpus spread for 7 processes on 2 CPUs"));
        assert!(
            why.contains("N = 4") && !why.contains("this machine has"),
            "{why}"
        );
        // Blocking waits are fastest on one CPU up to 16 agents, spread beyond.
        let (_, p, why) = choose(Some(WaitStrategy::Block), None, 12, 14, 8);
        assert_eq!(p, Placement::List(vec![0]));
        assert!(why.unwrap().contains("this machine has 8"));
        let (_, p, _) = choose(Some(WaitStrategy::Block), None, 50, 53, 2);
        assert_eq!(p, Placement::Spread);
        let (w, p, why) = choose(None, Some(Placement::Unpinned), 4, 6, 2);
        assert_eq!((w, p), (WaitStrategy::Yield, Placement::Unpinned));
        assert!(why.unwrap().starts_with("chose --wait yield for"));
        assert_eq!(
            choose(Some(WaitStrategy::Spin), Some(Placement::Split), 4, 6, 2),
            (WaitStrategy::Spin, Placement::Split, None)
        );
        assert_eq!(nearest_measured(0), 1);
        assert_eq!(nearest_measured(2), 1);
        assert_eq!(nearest_measured(3), 4);
        assert_eq!(nearest_measured(1000), 64);
    }
}
