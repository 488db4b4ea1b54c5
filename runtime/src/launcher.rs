//! Which parallel launcher started this process, read from the environment it sets.
//!
//! Each launcher exports the task's place in the job: Open MPI's `mpirun`
//! (`OMPI_COMM_WORLD_SIZE`, `OMPI_COMM_WORLD_RANK`), the PMI launchers of MPICH, Intel MPI and
//! Cray (`PMI_SIZE`, `PMI_RANK`), MVAPICH (`MV2_COMM_WORLD_SIZE`, `MV2_COMM_WORLD_RANK`) and
//! Slurm's `srun` (`SLURM_STEP_NUM_TASKS`, `SLURM_PROCID`; a batch script itself has
//! `SLURM_NTASKS` but no step, so it is not taken for a launch). The driver uses this to
//! refuse a build without MPI that was started as several tasks (each would run the whole job
//! into the same folder), and an MPI build whose world is smaller than the launch (tasks that
//! each initialised MPI alone, e.g. `srun` without its MPI plugin).

/// A launch: the launcher's name and this task's place in it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Launch {
    /// The launcher, in words (`mpirun (Open MPI)`, `srun (Slurm)`, ...).
    pub launcher: &'static str,
    /// Tasks it started.
    pub tasks: usize,
    /// This task's index among them, when the launcher says.
    pub task: Option<usize>,
}

/// The launch that started this process, if a launcher did.
pub fn detect() -> Option<Launch> {
    detect_from(|k| std::env::var(k).ok())
}

/// [`detect`] over any environment (`get` returns a variable's value).
pub fn detect_from(get: impl Fn(&str) -> Option<String>) -> Option<Launch> {
    const LAUNCHERS: [(&str, &str, &str); 4] = [
        ("mpirun (Open MPI)", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"),
        ("mpirun (MVAPICH)", "MV2_COMM_WORLD_SIZE", "MV2_COMM_WORLD_RANK"),
        ("an MPI launcher (PMI: MPICH, Intel MPI, Cray)", "PMI_SIZE", "PMI_RANK"),
        ("srun (Slurm)", "SLURM_STEP_NUM_TASKS", "SLURM_PROCID"),
    ];
    let num = |k: &str| get(k).and_then(|v| v.trim().parse::<usize>().ok());
    LAUNCHERS.iter().find_map(|&(launcher, size, rank)| {
        num(size).map(|tasks| Launch {
            launcher,
            tasks,
            task: num(rank),
        })
    })
}

/// True when a launcher (or a PMIx server, which exports only the rank) started this process.
pub fn launched() -> bool {
    detect().is_some() || std::env::var_os("PMIX_RANK").is_some()
}

impl Launch {
    /// The refusal of a build without MPI started as several tasks (`None` for one task).
    pub fn refuse_without_mpi(&self) -> Option<String> {
        if self.tasks <= 1 {
            return None;
        }
        let task = match self.task {
            Some(t) => format!("task {t} of {}", self.tasks),
            None => format!("one of {} tasks", self.tasks),
        };
        Some(format!(
            "{} started this csph as {task}, but it was built without MPI: every task would \
             run the whole job on its own into the same folder. Build it with `cargo build --release \
             --features mpi` against the cluster's MPI, or start one task (`-n 1`) for a run in one \
             process (`--emulate-ranks P` emulates P ranks there)",
            self.launcher
        ))
    }

    /// The refusal of an MPI world of `world` ranks that is smaller than the launch.
    pub fn refuse_world(&self, world: usize) -> Option<String> {
        if world >= self.tasks {
            return None;
        }
        Some(format!(
            "{} started {} tasks, but MPI joined them into a world of {world}: each task would run \
             the whole job alone. The launcher and the MPI csph was built against must agree (with \
             srun: `srun --mpi=pmix` or `--mpi=pmi2`, as the site's MPI needs; or use that MPI's \
             own mpirun)",
            self.launcher, self.tasks
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> Option<Launch> {
        let vars: Vec<(String, String)> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        detect_from(|k| vars.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone()))
    }

    #[test]
    fn each_launcher_is_recognised_with_its_task() {
        let l = env(&[("OMPI_COMM_WORLD_SIZE", "4"), ("OMPI_COMM_WORLD_RANK", "2")]).expect("open mpi");
        assert_eq!((l.tasks, l.task), (4, Some(2)));
        assert!(l.launcher.contains("Open MPI"));
        let l = env(&[("PMI_SIZE", "8"), ("PMI_RANK", "0")]).expect("pmi");
        assert_eq!((l.tasks, l.task), (8, Some(0)));
        let l = env(&[("SLURM_STEP_NUM_TASKS", "16"), ("SLURM_PROCID", "15")]).expect("srun");
        assert_eq!((l.tasks, l.task), (16, Some(15)));
        assert!(l.launcher.contains("srun"));
        let l = env(&[("MV2_COMM_WORLD_SIZE", "3")]).expect("mvapich");
        assert_eq!((l.tasks, l.task), (3, None));
    }

    #[test]
    fn a_batch_script_or_a_plain_shell_is_no_launch() {
        assert_eq!(env(&[]), None);
        // inside `sbatch`, before any srun: the allocation's task count, no step
        assert_eq!(env(&[("SLURM_NTASKS", "128"), ("SLURM_PROCID", "0")]), None);
        assert_eq!(env(&[("OMPI_COMM_WORLD_SIZE", "four")]), None);
    }

    #[test]
    fn several_tasks_without_mpi_or_in_too_small_a_world_are_refused() {
        let one = env(&[("SLURM_STEP_NUM_TASKS", "1"), ("SLURM_PROCID", "0")]).expect("srun -n 1");
        assert_eq!(one.refuse_without_mpi(), None);
        let four = env(&[("SLURM_STEP_NUM_TASKS", "4"), ("SLURM_PROCID", "1")]).expect("srun -n 4");
        let why = four.refuse_without_mpi().expect("refused");
        assert!(why.contains("task 1 of 4") && why.contains("--features mpi"), "{why}");
        assert_eq!(four.refuse_world(4), None);
        let why = four.refuse_world(1).expect("a world of one");
        assert!(why.contains("world of 1") && why.contains("--mpi=pmix"), "{why}");
    }
}
