//! The job `tessera farm slurm` writes, run on a real Slurm (docs/farm.md): a single-node
//! cluster on this machine (munged as user munge, slurmctld and slurmd with a slurm.conf under
//! a temporary directory: auth/munge, proctrack/linuxproc and task/none because a sandbox may
//! have no usable cgroups, select/cons_tres, one node with 2 CPUs in one default partition, its
//! own ports). The generated job array and its dependent merge are submitted with the
//! generated submit.sh, waited for with a bounded timeout, and the merged EXR is compared with
//! a single-machine render. The daemons this test started are stopped by their pids.
//!
//! Needs root and Debian's `slurm-wlm` and `munge` (`.ci/run` installs them). Without them the
//! test prints `SKIPPED` and why to the terminal (not to the captured output) and returns;
//! with `TESSERA_REQUIRE_SLURM=1` (set by `.ci/run` when it runs as root) a Slurm that does not
//! start is a failure instead. Cost: ~15 s (3 parts of 64x48 x 12 frames, the daemons' start).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use tessera_tests::*;

/// Says why the test did not run, where the user sees it even when the output is captured,
/// or fails when Slurm is required.
fn skip(why: &str) {
    assert!(
        std::env::var_os("TESSERA_REQUIRE_SLURM").is_none(),
        "TESSERA_REQUIRE_SLURM is set but Slurm cannot run: {why}"
    );
    let _ = writeln!(
        std::io::stderr(),
        "\nSKIPPED slurm test (a_farm_job_runs_on_a_real_slurm...): {why}\n"
    );
}

/// A single-node Slurm cluster started by this test; dropping it stops its daemons by pid.
struct Cluster {
    dir: tempfile::TempDir,
    pids: Vec<(String, u32)>,
}

fn sh(cmd: &str, args: &[&str]) -> Result<String, String> {
    let o = Command::new(cmd)
        .args(args)
        .output()
        .map_err(|e| format!("{cmd}: {e}"))?;
    if !o.status.success() {
        return Err(format!("{cmd} {}: {}", args.join(" "), stderr(&o).trim()));
    }
    Ok(String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn wait_for_file(path: &Path, secs: u64) -> Option<u32> {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(secs) {
        if let Some(pid) = std::fs::read_to_string(path)
            .ok()
            .and_then(|s| s.trim().parse().ok())
        {
            return Some(pid);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(3)..].join(" | ")
}

impl Cluster {
    /// Starts munged, slurmctld and slurmd; `Err` says why it cannot.
    fn start() -> Result<Cluster, String> {
        if sh("id", &["-u"])? != "0" {
            return Err("not root (slurmd and munged must run as root and munge)".into());
        }
        for tool in [
            "munged",
            "mungekey",
            "slurmctld",
            "slurmd",
            "sbatch",
            "scontrol",
            "sinfo",
            "runuser",
        ] {
            if sh("sh", &["-c", &format!("command -v {tool}")]).is_err() {
                return Err(format!(
                    "`{tool}` not found (apt-get install slurm-wlm munge; .ci/run does)"
                ));
            }
        }
        let dir = tempfile::Builder::new()
            .prefix("tessera-slurm")
            .tempdir()
            .map_err(|e| e.to_string())?;
        let mut cluster = Cluster {
            dir,
            pids: Vec::new(),
        };
        let t = cluster.dir.path().to_path_buf();
        let s = |p: &Path| p.display().to_string();
        sh("chmod", &["755", &s(&t)])?;
        let munge = t.join("munge");
        std::fs::create_dir(&munge).map_err(|e| e.to_string())?;
        let key = munge.join("munge.key");
        sh("mungekey", &["-c", "-k", &s(&key)])?;
        sh("chown", &["-R", "munge:munge", &s(&munge)])?;
        sh("chmod", &["600", &s(&key)])?;
        let socket = munge.join("munge.socket");
        sh(
            "runuser",
            &[
                "-u",
                "munge",
                "--",
                "munged",
                &format!("--key-file={}", s(&key)),
                &format!("--socket={}", s(&socket)),
                &format!("--pid-file={}", s(&munge.join("munged.pid"))),
                &format!("--log-file={}", s(&munge.join("munged.log"))),
                &format!("--seed-file={}", s(&munge.join("munged.seed"))),
            ],
        )?;
        let pid = wait_for_file(&munge.join("munged.pid"), 10)
            .ok_or_else(|| format!("munged wrote no pid: {}", tail(&munge.join("munged.log"))))?;
        cluster.pids.push(("munged".into(), pid));

        let host = sh("hostname", &[])?;
        for d in ["state", "spool"] {
            std::fs::create_dir(t.join(d)).map_err(|e| e.to_string())?;
        }
        let conf = t.join("slurm.conf");
        let text = format!(
            "ClusterName=tesseraci\nSlurmctldHost={host}\nSlurmUser=root\nSlurmdUser=root\n\
             SlurmctldPort={}\nSlurmdPort={}\nAuthType=auth/munge\nCredType=cred/munge\n\
             AuthInfo=socket={}\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
             SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
             JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
             MpiDefault=none\nReturnToService=2\nMinJobAge=600\n\
             StateSaveLocation={t}/state\nSlurmdSpoolDir={t}/spool\n\
             SlurmctldPidFile={t}/slurmctld.pid\nSlurmdPidFile={t}/slurmd.pid\n\
             SlurmctldLogFile={t}/slurmctld.log\nSlurmdLogFile={t}/slurmd.log\n\
             NodeName={host} CPUs=2 State=UNKNOWN\n\
             PartitionName=ci Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
            free_port(),
            free_port(),
            s(&socket),
            t = s(&t),
        );
        std::fs::write(&conf, text).map_err(|e| e.to_string())?;
        for daemon in ["slurmctld", "slurmd"] {
            sh(daemon, &["-f", &s(&conf)])?;
            let pid = wait_for_file(&t.join(format!("{daemon}.pid")), 20).ok_or_else(|| {
                format!(
                    "{daemon} wrote no pid: {}",
                    tail(&t.join(format!("{daemon}.log")))
                )
            })?;
            cluster.pids.push((daemon.into(), pid));
        }
        // The node reports in.
        let t0 = Instant::now();
        loop {
            let state = cluster
                .run("sinfo", &["-h", "-o", "%T"])
                .unwrap_or_default();
            if state.contains("idle") {
                break;
            }
            if t0.elapsed() > Duration::from_secs(30) {
                return Err(format!(
                    "the node did not become idle (`{state}`): {}",
                    tail(&t.join("slurmd.log"))
                ));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Ok(cluster)
    }

    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }

    /// Runs a Slurm client against this cluster.
    fn run(&self, cmd: &str, args: &[&str]) -> Result<String, String> {
        let o = Command::new(cmd)
            .args(args)
            .env("SLURM_CONF", self.conf())
            .output()
            .map_err(|e| format!("{cmd}: {e}"))?;
        if !o.status.success() {
            return Err(format!("{cmd}: {}", stderr(&o).trim()));
        }
        Ok(String::from_utf8_lossy(&o.stdout).trim().to_string())
    }

    /// The state of job `id` (`COMPLETED`, `PENDING`, ...) and its reason.
    fn job_state(&self, id: &str) -> (String, String) {
        let text = self
            .run("scontrol", &["show", "job", id])
            .unwrap_or_default();
        let field = |k: &str| {
            text.split_whitespace()
                .find_map(|w| w.strip_prefix(k))
                .unwrap_or_default()
                .to_string()
        };
        (field("JobState="), field("Reason="))
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Only the daemons this test started, by pid; slurmd before slurmctld before munged.
        for (_, pid) in self.pids.iter().rev() {
            let _ = Command::new("kill").arg(pid.to_string()).status();
            let t = Instant::now();
            while Path::new(&format!("/proc/{pid}")).exists() && t.elapsed().as_secs() < 10 {
                // A zombie (our child not yet reaped) has no cmdline: it is gone.
                if std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| c.is_empty()) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

#[test]
fn a_farm_job_runs_on_a_real_slurm_and_merges_into_the_single_render() {
    let cluster = match Cluster::start() {
        Ok(c) => c,
        Err(why) => return skip(&why),
    };
    let work = tempfile::tempdir().unwrap();
    let d = work.path();
    let options = ["--resolution", "64x48", "--seed", "5", "--frames", "12"];
    let mut args = vec![
        "farm",
        "slurm",
        "default",
        "--parts",
        "3",
        "--cpus-per-task",
        "1",
    ];
    args.extend(options);
    args.extend(["--out", "job"]);
    let o = run_in(d, &args);
    assert!(o.status.success(), "farm slurm: {}", stderr(&o));
    let job = d.join("job");
    let submitted = Command::new("bash")
        .arg(job.join("submit.sh"))
        .env("SLURM_CONF", cluster.conf())
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap();
    assert!(
        submitted.status.success(),
        "submit.sh: {}",
        stderr(&submitted)
    );
    let ids = std::fs::read_to_string(job.join("job-ids")).unwrap();
    let (array, merge) = ids.trim().split_once(' ').expect("two job ids");
    eprintln!("{}", String::from_utf8_lossy(&submitted.stdout));

    // Bounded wait for the merge, which runs only after every part succeeded.
    let t = Instant::now();
    let state = loop {
        let (state, reason) = cluster.job_state(merge);
        if state == "COMPLETED" {
            break state;
        }
        let stuck = reason.contains("DependencyNeverSatisfied");
        if stuck || ["FAILED", "CANCELLED", "TIMEOUT"].contains(&state.as_str()) {
            panic!(
                "merge job {merge}: {state} ({reason}); part logs: {}",
                (0..3)
                    .map(|i| tail(&job.join(format!("logs/part-{i}.log"))))
                    .collect::<Vec<_>>()
                    .join(" || ")
            );
        }
        assert!(
            t.elapsed() < Duration::from_secs(180),
            "timeout: merge job {merge} still {state} ({reason}) after 180 s"
        );
        std::thread::sleep(Duration::from_millis(250));
    };
    eprintln!(
        "slurm: array {array} and merge {merge} {state} in {:.1} s",
        t.elapsed().as_secs_f64()
    );

    // Every part ran as an array task and says so in its stats.
    for i in 0..3 {
        let s = read_stats(&job.join(format!("parts/part-{i:03}.json")));
        assert_eq!(s["part"]["slurm"]["array_task_id"], i.to_string());
        assert_eq!(s["part"]["slurm"]["array_job_id"], array);
    }
    let mut single = vec!["render", "--quiet"];
    single.extend(options);
    single.extend(["--out", "single.exr"]);
    let o = run_in(d, &single);
    assert!(o.status.success(), "{}", stderr(&o));
    let (m, s) = (
        read_exr(&job.join("merged.exr")).unwrap(),
        read_exr(&d.join("single.exr")).unwrap(),
    );
    assert_eq!(m.samples, s.samples, "sample counts");
    let ulps = m
        .rgb
        .iter()
        .zip(&s.rgb)
        .flat_map(|(a, b)| {
            (0..3).map(move |c| (a[c].to_bits() as i64 - b[c].to_bits() as i64).abs())
        })
        .max()
        .unwrap();
    eprintln!("merged vs single render: at most {ulps} ulp");
    assert!(ulps <= 1, "{ulps} ulps (bound: 1)");
}
