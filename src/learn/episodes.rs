//! Where a recipe's episodes run: on this machine's threads ([`Local`]) or
//! on workers elsewhere ([`Remote`], which Python's `mhs_des.train` feeds
//! from a Ray cluster), behind one [`Runner`] trait, so a recipe is written
//! once and asks for episodes without knowing where they run.
//!
//! An episode is a pure function of its plant, its dispatcher and its seed,
//! so a runner only moves work around: the throughputs, and so every
//! checkpoint, are the same bits wherever the episodes ran. A remote runner
//! hands out [`Task`]s (one dispatcher on a few seeds of one plant, as
//! JSON), takes back their throughputs and checks them against what it
//! asked for; a worker that dies costs a task's time, never a result.

use crate::model::layout::Layout;
use crate::model::plant::Plant;
use crate::policy::scorer::{Scorer, ScorerShape, ScorerWeights};
use crate::policy::Heuristic;
use crate::sim::episode::run_episode;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::mpsc::{Receiver, Sender, SyncSender};
use std::sync::{Arc, Mutex};

/// Why episodes could not be had.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunnerError {
    /// The side that runs a remote runner's tasks stopped answering (it
    /// failed, or gave up after its retries).
    #[error("the episode workers stopped: {0}")]
    Stopped(String),
    /// An answer that does not fit the tasks asked (a bug, or a worker of
    /// another version).
    #[error("the episode workers answered wrongly: {0}")]
    Answer(String),
    /// A task or plant that could not be read (a worker of another version).
    #[error("a task could not be read: {0}")]
    Task(String),
}

/// Who decides in an episode: the rule-shaped actors or a heuristic for the
/// incoming points (the junction rule at the junctions).
#[derive(Debug, Clone, PartialEq)]
pub enum Dispatcher {
    /// Rule-shaped actors with these weights, for both classes.
    Scorer(ScorerWeights),
    /// A heuristic with the junction rule.
    Heuristic(Heuristic),
}

impl Dispatcher {
    /// One episode of `plant` on `seed`: its throughput.
    pub fn episode(&self, plant: &Arc<Plant>, seed: u64) -> u64 {
        match self {
            Dispatcher::Scorer(w) => {
                // The recipes make weights of the plant's shape; a task
                // from elsewhere is checked by `Task::dispatcher` first.
                let Ok(mut i) = Scorer::new(plant, w.clone(), "search") else {
                    return 0;
                };
                let mut j = i.clone();
                run_episode(plant, seed, &mut i, &mut j).throughput
            }
            Dispatcher::Heuristic(h) => {
                let (mut i, mut j) = (*h, Heuristic::JunctionRule);
                run_episode(plant, seed, &mut i, &mut j).throughput
            }
        }
    }
}

/// Some dispatchers on some seeds of one plant: every row on every seed.
#[derive(Debug, Clone)]
pub struct Grid<'a> {
    /// The plant.
    pub plant: &'a Arc<Plant>,
    /// The dispatchers.
    pub rows: Vec<Dispatcher>,
    /// The seeds, the same for every row.
    pub seeds: Vec<u64>,
}

/// Throughput per grid, row and seed, `[grid][row][seed]`.
pub type Throughputs = Vec<Vec<Vec<u64>>>;

/// Runs the episodes of grids.
pub trait Runner: Sync {
    /// Every grid's rows on its seeds, `tick` called once per finished
    /// episode (from any thread).
    fn run(&self, grids: &[Grid<'_>], tick: &(dyn Fn() + Sync))
        -> Result<Throughputs, RunnerError>;
}

/// This machine: rayon's threads, every episode of a call in parallel.
#[derive(Debug, Clone, Copy, Default)]
pub struct Local;

impl Runner for Local {
    fn run(
        &self,
        grids: &[Grid<'_>],
        tick: &(dyn Fn() + Sync),
    ) -> Result<Throughputs, RunnerError> {
        let cells: Vec<(usize, usize, usize)> = grids
            .iter()
            .enumerate()
            .flat_map(|(g, grid)| {
                let seeds = grid.seeds.len();
                (0..grid.rows.len()).flat_map(move |r| (0..seeds).map(move |s| (g, r, s)))
            })
            .collect();
        let flat: Vec<u64> = cells
            .par_iter()
            .map(|&(g, r, s)| {
                let grid = &grids[g];
                let t = grid.rows[r].episode(grid.plant, grid.seeds[s]);
                tick();
                t
            })
            .collect();
        let mut it = flat.into_iter();
        Ok(grids
            .iter()
            .map(|g| {
                let n = g.seeds.len();
                (0..g.rows.len())
                    .map(|_| it.by_ref().take(n).collect())
                    .collect()
            })
            .collect())
    }
}

/// A recipe's way to its episodes: a runner, and who hears of each
/// finished one (a progress bar).
#[derive(Clone, Copy)]
pub struct Episodes<'a> {
    runner: &'a dyn Runner,
    tick: &'a (dyn Fn() + Sync),
}

impl std::fmt::Debug for Episodes<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Episodes")
    }
}

impl<'a> Episodes<'a> {
    /// Episodes on `runner`, `tick` called once per finished one.
    pub fn new(runner: &'a dyn Runner, tick: &'a (dyn Fn() + Sync)) -> Episodes<'a> {
        Episodes { runner, tick }
    }

    /// Episodes on this machine's threads.
    pub fn local(tick: &'a (dyn Fn() + Sync)) -> Episodes<'a> {
        Episodes::new(&Local, tick)
    }

    /// Every grid's throughputs, `[grid][row][seed]`.
    pub fn grids(&self, grids: &[Grid<'_>]) -> Result<Throughputs, RunnerError> {
        self.runner.run(grids, self.tick)
    }

    /// `rows` on every seed of `seeds` on `plant`, `[row][seed]`.
    pub fn grid(
        &self,
        plant: &Arc<Plant>,
        rows: Vec<Dispatcher>,
        seeds: &[u64],
    ) -> Result<Vec<Vec<u64>>, RunnerError> {
        let grid = Grid {
            plant,
            rows,
            seeds: seeds.to_vec(),
        };
        Ok(self.grids(std::slice::from_ref(&grid))?.remove(0))
    }

    /// Heuristic `h` (with the junction rule) on every seed.
    pub fn heuristic(
        &self,
        plant: &Arc<Plant>,
        h: Heuristic,
        seeds: &[u64],
    ) -> Result<Vec<u64>, RunnerError> {
        Ok(self
            .grid(plant, vec![Dispatcher::Heuristic(h)], seeds)?
            .remove(0))
    }
}

/// A dispatcher as a task carries it: weights as their bit patterns, so
/// that no decimal round trip can change one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Sent {
    Scorer {
        shape: ScorerShape,
        bits: Vec<Vec<u32>>,
    },
    Heuristic(Heuristic),
}

/// One unit of remote work: a dispatcher on a few seeds of one plant. Its
/// answer is the throughput on each seed, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// The plant, by the number [`Ask::plants`] gave it.
    pub plant: u32,
    /// The plant's layout hash (a worker checks the plant it built).
    pub layout_hash: String,
    dispatcher: Sent,
    /// The seeds.
    pub seeds: Vec<u64>,
}

impl Task {
    fn new(plant: u32, hash: u64, d: &Dispatcher, seeds: &[u64]) -> Task {
        let dispatcher = match d {
            Dispatcher::Scorer(w) => Sent::Scorer {
                shape: w.shape,
                bits: w
                    .tensors
                    .iter()
                    .map(|t| t.iter().map(|x| x.to_bits()).collect())
                    .collect(),
            },
            Dispatcher::Heuristic(h) => Sent::Heuristic(*h),
        };
        Task {
            plant,
            layout_hash: format!("{hash:016x}"),
            dispatcher,
            seeds: seeds.to_vec(),
        }
    }

    /// The dispatcher, checked against the plant it is to run on.
    fn dispatcher(&self, plant: &Arc<Plant>) -> Result<Dispatcher, RunnerError> {
        Ok(match &self.dispatcher {
            Sent::Heuristic(h) => Dispatcher::Heuristic(*h),
            Sent::Scorer { shape, bits } => {
                let tensors = bits
                    .iter()
                    .map(|t| t.iter().map(|&b| f32::from_bits(b)).collect())
                    .collect();
                let w = ScorerWeights {
                    shape: *shape,
                    tensors,
                };
                Scorer::new(plant, w.clone(), "task")
                    .map_err(|e| RunnerError::Task(e.to_string()))?;
                Dispatcher::Scorer(w)
            }
        })
    }

    /// The task as JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// A plant as a worker builds it: its layout as JSON.
pub fn plant_json(plant: &Plant) -> String {
    serde_json::to_string(&plant.layout).unwrap_or_default()
}

/// Builds the plant of a [`plant_json`] text.
pub fn plant_of_json(text: &str) -> Result<Plant, RunnerError> {
    let layout: Layout =
        serde_json::from_str(text).map_err(|e| RunnerError::Task(format!("plant: {e}")))?;
    Plant::compile(layout, "task").map_err(|e| RunnerError::Task(format!("plant: {e}")))
}

/// Runs a task on its plant (built from the [`plant_json`] the task names):
/// the throughput on each of its seeds, in order, one after the other on
/// the calling thread.
pub fn run_task(plant: &Arc<Plant>, task_json: &str) -> Result<Vec<u64>, RunnerError> {
    let task: Task =
        serde_json::from_str(task_json).map_err(|e| RunnerError::Task(format!("task: {e}")))?;
    let hash = format!("{:016x}", plant.layout_hash);
    if hash != task.layout_hash {
        return Err(RunnerError::Task(format!(
            "the task is for layout hash {}, the plant given is {hash}",
            task.layout_hash
        )));
    }
    let d = task.dispatcher(plant)?;
    Ok(task.seeds.iter().map(|&s| d.episode(plant, s)).collect())
}

/// One batch of remote work: the plants new to the workers (number and
/// [`plant_json`]) and the tasks, whose answers come back in this order.
#[derive(Debug, Clone, Default)]
pub struct Ask {
    /// Plants first named in this batch.
    pub plants: Vec<(u32, String)>,
    /// The tasks.
    pub tasks: Vec<Task>,
}

/// The answer to an [`Ask`]: each task's throughputs, or why there are none.
pub type Answer = Result<Vec<Vec<u64>>, String>;

/// A runner whose episodes run wherever its [`Driver`] sends them: each
/// call becomes one [`Ask`] and waits for its answer.
#[derive(Debug)]
pub struct Remote {
    asks: SyncSender<Ask>,
    answers: Mutex<Receiver<Answer>>,
    /// Plants the workers know, by layout hash and name.
    known: Mutex<Vec<(u64, String)>>,
    seeds_per_task: usize,
}

/// The other end of a [`Remote`]: takes its asks, gives its answers.
#[derive(Debug)]
pub struct Driver {
    /// Where the runner's asks arrive (closed when the recipe has ended).
    pub asks: Receiver<Ask>,
    /// Where the answers go (dropping it stops the recipe with an error).
    pub answers: Sender<Answer>,
}

impl Remote {
    /// A remote runner whose tasks hold at most `seeds_per_task` seeds, and
    /// its driver.
    pub fn new(seeds_per_task: usize) -> (Remote, Driver) {
        let (ask_tx, ask_rx) = std::sync::mpsc::sync_channel(1);
        let (ans_tx, ans_rx) = std::sync::mpsc::channel();
        let remote = Remote {
            asks: ask_tx,
            answers: Mutex::new(ans_rx),
            known: Mutex::new(Vec::new()),
            seeds_per_task: seeds_per_task.max(1),
        };
        let driver = Driver {
            asks: ask_rx,
            answers: ans_tx,
        };
        (remote, driver)
    }

    /// The plant's number, and its JSON where the workers have not seen it.
    fn number(&self, plant: &Plant) -> (u32, Option<String>) {
        let mut known = self.known.lock().unwrap_or_else(|e| e.into_inner());
        let key = (plant.layout_hash, plant.name.clone());
        if let Some(i) = known.iter().position(|k| *k == key) {
            return (i as u32, None);
        }
        known.push(key);
        ((known.len() - 1) as u32, Some(plant_json(plant)))
    }
}

impl Runner for Remote {
    fn run(
        &self,
        grids: &[Grid<'_>],
        tick: &(dyn Fn() + Sync),
    ) -> Result<Throughputs, RunnerError> {
        let mut ask = Ask::default();
        // (grid, row, first seed) of each task, to put the answers back.
        let mut place = Vec::new();
        for (g, grid) in grids.iter().enumerate() {
            let (n, new) = self.number(grid.plant);
            if let Some(json) = new {
                ask.plants.push((n, json));
            }
            for (r, row) in grid.rows.iter().enumerate() {
                for (c, chunk) in grid.seeds.chunks(self.seeds_per_task).enumerate() {
                    ask.tasks
                        .push(Task::new(n, grid.plant.layout_hash, row, chunk));
                    place.push((g, r, c * self.seeds_per_task));
                }
            }
        }
        let sizes: Vec<usize> = ask.tasks.iter().map(|t| t.seeds.len()).collect();
        self.asks
            .send(ask)
            .map_err(|_| RunnerError::Stopped("the driver is gone".into()))?;
        let answers = self.answers.lock().unwrap_or_else(|e| e.into_inner());
        let answer = answers
            .recv()
            .map_err(|_| RunnerError::Stopped("the driver is gone".into()))?
            .map_err(RunnerError::Stopped)?;
        if answer.len() != sizes.len() {
            return Err(RunnerError::Answer(format!(
                "{} answers to {} tasks",
                answer.len(),
                sizes.len()
            )));
        }
        let mut out: Throughputs = grids
            .iter()
            .map(|g| vec![vec![0; g.seeds.len()]; g.rows.len()])
            .collect();
        for (t, (a, &(g, r, from))) in answer.iter().zip(&place).enumerate() {
            if a.len() != sizes[t] {
                return Err(RunnerError::Answer(format!(
                    "task {t} has {} seeds and {} answers",
                    sizes[t],
                    a.len()
                )));
            }
            out[g][r][from..from + a.len()].copy_from_slice(a);
            for _ in a {
                tick();
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grids(plant: &Arc<Plant>) -> Vec<Grid<'_>> {
        let shape = ScorerShape::for_plant(plant, 2);
        let w = ScorerWeights::high_spirit(shape);
        vec![
            Grid {
                plant,
                rows: vec![
                    Dispatcher::Scorer(w),
                    Dispatcher::Heuristic(Heuristic::Random),
                ],
                seeds: vec![3, 4, 5],
            },
            Grid {
                plant,
                rows: vec![Dispatcher::Heuristic(Heuristic::Low)],
                seeds: vec![7],
            },
        ]
    }

    /// A driver that runs each task with [`run_task`], as a worker would.
    fn serve(driver: Driver) -> std::thread::JoinHandle<usize> {
        std::thread::spawn(move || {
            let mut plants = Vec::new();
            let mut asks = 0;
            while let Ok(ask) = driver.asks.recv() {
                asks += 1;
                for (n, json) in ask.plants {
                    assert_eq!(n as usize, plants.len());
                    plants.push(Arc::new(plant_of_json(&json).unwrap()));
                }
                let answer = ask
                    .tasks
                    .iter()
                    .map(|t| run_task(&plants[t.plant as usize], &t.to_json()).unwrap())
                    .collect();
                driver.answers.send(Ok(answer)).unwrap();
            }
            asks
        })
    }

    #[test]
    fn a_remote_run_is_the_local_run() {
        let plant = Arc::new(Plant::tiny());
        let local = Local.run(&grids(&plant), &|| {}).unwrap();
        let (remote, driver) = Remote::new(2);
        let worker = serve(driver);
        let ticks = std::sync::atomic::AtomicUsize::new(0);
        let tick = || {
            ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let far = remote.run(&grids(&plant), &tick).unwrap();
        assert_eq!(far, local);
        assert_eq!(ticks.into_inner(), 7);
        drop(remote);
        assert_eq!(worker.join().unwrap(), 1);
    }

    #[test]
    fn a_wrong_or_missing_answer_is_an_error() {
        let plant = Arc::new(Plant::tiny());
        let (remote, driver) = Remote::new(2);
        let t = std::thread::spawn(move || {
            let ask = driver.asks.recv().unwrap();
            let mut short: Vec<Vec<u64>> =
                ask.tasks.iter().map(|t| vec![1; t.seeds.len()]).collect();
            short[0].pop();
            driver.answers.send(Ok(short)).unwrap();
            let _ = driver.asks.recv().unwrap();
            driver.answers.send(Err("worker died".into())).unwrap();
            let _ = driver.asks.recv().unwrap();
            // The driver goes away without answering.
        });
        let e = remote.run(&grids(&plant), &|| {}).unwrap_err();
        assert!(matches!(e, RunnerError::Answer(_)), "{e}");
        let e = remote.run(&grids(&plant), &|| {}).unwrap_err();
        assert!(e.to_string().contains("worker died"), "{e}");
        let e = remote.run(&grids(&plant), &|| {}).unwrap_err();
        assert!(matches!(e, RunnerError::Stopped(_)), "{e}");
        t.join().unwrap();
    }

    #[test]
    fn a_task_for_another_plant_is_refused() {
        let tiny = Arc::new(Plant::tiny());
        let three = Arc::new(Plant::three_loop());
        let t = Task::new(
            0,
            tiny.layout_hash,
            &Dispatcher::Heuristic(Heuristic::Low),
            &[1],
        );
        assert!(run_task(&three, &t.to_json()).is_err());
        assert_eq!(run_task(&tiny, &t.to_json()).unwrap().len(), 1);
    }
}
