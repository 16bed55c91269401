//! No allocation per tick: the plant, agent and coordinator loops — over real iceoryx2, and
//! over Unix sockets (`hmas-uds`), each on a thread of this test process — count, with a
//! counting global allocator, what their own thread allocates from tick 200 to their last tick
//! (set-up and the first ticks, when connections are made lazily, are not per tick). The only
//! allocation left per tick is iceoryx2's own, one per published sample; over Unix sockets
//! there is none.

// A global allocator is `unsafe` to implement: this file only forwards to the system allocator
// and counts.
#![allow(unsafe_code)]

use hmas_links::{cleanup_stale, Args, Link, LinkArgs};
use hmas_model::Model;
use hmas_plumbing::Common;
use hmas_runtime::agent::AgentTask;
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::plant::{Pacing, PlantTask};
use hmas_runtime::wait::{WaitStrategy, Waiting};
use hmas_runtime::LoopMode;
use hmas_tests::scenario;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static MINE: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn count() {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    MINE.with(|c| c.set(c.get() + 1));
}

// SAFETY: every call is forwarded unchanged to `System`, which upholds the contract.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts what the calling thread allocates between its tick `FROM` and its last tick.
struct Window {
    at_from: u64,
    at_last: u64,
    ticks: u64,
}

/// The first tick counted (warm-up: caches, lazily opened connections).
const FROM: u64 = 200;

impl Window {
    fn new() -> Self {
        Self {
            at_from: 0,
            at_last: 0,
            ticks: 0,
        }
    }

    fn tick(&mut self, k: u64) {
        let mine = MINE.with(|c| c.get());
        if k == FROM {
            self.at_from = mine;
        }
        if k >= FROM {
            (self.at_last, self.ticks) = (mine, k - FROM);
        }
    }

    fn allocations(&self) -> u64 {
        self.at_last - self.at_from
    }
}

#[test]
fn the_loops_allocate_nothing_per_tick() {
    let dir = std::env::temp_dir().join(format!("hmas-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = dir.join("runs");
    cleanup_stale(&base).unwrap();
    let run = hmas_links::create_run(&base).unwrap();
    let file = dir.join("fig3.toml");
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    std::fs::write(&file, text.replace("duration = 30.0", "duration = 3.0")).unwrap();
    let loaded = hmas_plumbing::load(&file).unwrap();
    let n = loaded.model.agents();
    let common = Args {
        common: Common {
            run: run.id().to_owned(),
            base: base.clone(),
            scenario: file.clone(),
            wait: WaitStrategy::Block,
            peers_block: false,
            mode: LoopMode::Lockstep,
            timeout_ms: 20_000,
        },
        link: LinkArgs {
            link: Link::Iceoryx2,
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
        },
    };
    let counted: Vec<(String, u64, u64)> = std::thread::scope(|s| {
        let (common, loaded) = (&common, &loaded);
        let coordinator = s.spawn(move || {
            let mut w = Window::new();
            hmas_coordinator::run(common, loaded, &mut |k| w.tick(k)).unwrap();
            ("coordinator".to_string(), w.allocations(), w.ticks)
        });
        let agents: Vec<_> = (0..n)
            .map(|i| {
                s.spawn(move || {
                    let mut w = Window::new();
                    hmas_agent::run(common, &hmas_agent::Agents(i..i + 1), loaded, &mut |k| {
                        w.tick(k)
                    })
                    .unwrap();
                    (format!("agent {i}"), w.allocations(), w.ticks)
                })
            })
            .collect();
        let pacing = Pacing::LOCKSTEP;
        let mut w = Window::new();
        hmas_plant::run(common, loaded, n + 1, pacing, &mut |k| w.tick(k)).unwrap();
        let mut all = vec![("plant".to_string(), w.allocations(), w.ticks)];
        all.push(coordinator.join().unwrap());
        all.extend(agents.into_iter().map(|a| a.join().unwrap()));
        all
    });
    drop(run);
    // iceoryx2 0.10 itself allocates one small shared state (an `Rc`) per loaned sample
    // (`SampleMutUninit::new` → `ChunkMutSharedState::new`), and each role publishes one
    // sample per tick (paper-fig3 raises no events). That is the bound: nothing of ours.
    for (who, allocations, ticks) in &counted {
        println!("{who}: {allocations} allocations in {ticks} ticks");
        assert!(*ticks > 2_000, "{who} ran {ticks} ticks");
        assert!(
            *allocations <= *ticks,
            "{who} allocated {allocations} times in {ticks} ticks: more than iceoryx2's one per \
             published sample"
        );
    }
}

#[test]
fn the_loops_over_unix_sockets_allocate_nothing_per_tick() {
    let name = "paper-fig3.toml";
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    let text = text.replace("duration = 30.0", "duration = 3.0");
    let model = Model::load(&text, name).unwrap();
    let hash = hmas_model::model::scenario_hash(&text);
    let n = model.agents();
    let path = std::env::temp_dir().join(format!("hmas-alloc-{}.sock", std::process::id()));
    let timeout = Duration::from_secs(20);
    let waiting = Waiting::new(WaitStrategy::Block, timeout);
    let counted: Vec<(String, u64, u64)> = std::thread::scope(|s| {
        let (model, path, waiting) = (&model, &path, &waiting);
        let coordinator = s.spawn(move || {
            let mut ports =
                hmas_uds::CoordinatorLink::connect(path, hash, waiting.clone()).unwrap();
            let mut task = CoordinatorTask::new(model);
            let mut w = Window::new();
            hmas_runtime::coordinator::run(&mut ports, &mut task, &mut |k| w.tick(k)).unwrap();
            ("coordinator".to_string(), w.allocations(), w.ticks)
        });
        let agents: Vec<_> = (0..n)
            .map(|i| {
                s.spawn(move || {
                    let mut ports =
                        hmas_uds::AgentLink::connect(path, i, hash, waiting.clone()).unwrap();
                    let task = AgentTask::new(model, i, hash).unwrap();
                    let mut w = Window::new();
                    hmas_runtime::agent::run(
                        &mut ports,
                        std::slice::from_ref(&task),
                        false,
                        &mut |k| w.tick(k),
                    )
                    .unwrap();
                    (format!("agent {i}"), w.allocations(), w.ticks)
                })
            })
            .collect();
        let pacing = Pacing::LOCKSTEP;
        let mut hub = hmas_uds::Hub::bind(path, n, hash, waiting.clone()).unwrap();
        let mut task = PlantTask::new(model, hash);
        let mut w = Window::new();
        let (end, _) =
            hmas_runtime::plant::run(&mut hub, &mut task, n + 1, pacing, timeout, &mut |k, _| {
                w.tick(k)
            });
        end.unwrap();
        let mut all = vec![("plant".to_string(), w.allocations(), w.ticks)];
        all.push(coordinator.join().unwrap());
        all.extend(agents.into_iter().map(|a| a.join().unwrap()));
        all
    });
    for (who, allocations, ticks) in &counted {
        println!("{who}: {allocations} allocations in {ticks} ticks");
        assert!(*ticks > 2_000, "{who} ran {ticks} ticks");
        assert_eq!(*allocations, 0, "{who} allocated in its loop");
    }
}
