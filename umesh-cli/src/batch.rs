//! `umesh batch`: many meshes, one output folder each, with the options of
//! `umesh build`. A mesh whose folder is complete (its report.json and every
//! file it lists) is skipped, so a killed batch is rerun as it was started;
//! a failing mesh is recorded and the batch goes on. Shards (`--shard I/N`,
//! or a Slurm job array's or a Kubernetes Indexed Job's index) take every
//! N-th mesh of the list, so N jobs over one list and one output folder
//! never build the same mesh. Each run writes its summary (`summary.json`
//! and `summary.md`, or `summary-shard-I-of-N.*` for a shard) after every
//! mesh; `umesh batch --merge DIR` joins the shards' summaries.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;
use umesh_io::Overwrite;

/// Arguments of `umesh batch`.
#[derive(Args, Debug)]
pub struct BatchArgs {
    /// A folder of meshes (.obj, .ply, .gltf, .glb, optionally .gz; not
    /// recursive; in name order), or a text file with one mesh path per
    /// line (relative to the file's folder; blank lines and lines starting
    /// with # are skipped).
    #[arg(required_unless_present = "merge")]
    list: Option<PathBuf>,
    /// Output folder: one folder per mesh (named by its file stem, `-2`,
    /// `-3`… for repeated stems) and the summary.
    #[arg(long, short, required_unless_present = "merge")]
    output: Option<PathBuf>,
    /// This run's share: every N-th mesh, starting at the I-th (I in
    /// 0..N). Without it the shard comes from SLURM_ARRAY_TASK_ID (less
    /// SLURM_ARRAY_TASK_MIN) and SLURM_ARRAY_TASK_COUNT, or from
    /// JOB_COMPLETION_INDEX with --shard-count; otherwise every mesh.
    #[arg(long, value_name = "I/N", value_parser = parse_shard)]
    shard: Option<Shard>,
    /// The shard count of a Kubernetes Indexed Job (its `completions`),
    /// whose JOB_COMPLETION_INDEX gives the shard.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    shard_count: Option<u32>,
    /// Join the shard summaries in this folder into summary.json and
    /// summary.md (exit code 1 if a shard is missing or a mesh failed).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["list", "output", "shard", "shard_count"])]
    merge: Option<PathBuf>,
    /// The options of every build.
    #[command(flatten)]
    options: crate::build::BuildOptions,
}

/// Shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based.
    pub index: u32,
    /// At least 1.
    pub count: u32,
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    let bad = || format!("'{s}' is not I/N with 0 ≤ I < N (for example 0/4)");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (index, count): (u32, u32) =
        (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if count == 0 || index >= count {
        return Err(bad());
    }
    Ok(Shard { index, count })
}

/// The shard from the flags or the job scheduler's environment.
fn shard_of(args: &BatchArgs, env: &dyn Fn(&str) -> Option<String>) -> Result<Shard> {
    if let Some(s) = args.shard {
        return Ok(s);
    }
    let num = |name: &str| -> Result<Option<u32>> {
        env(name)
            .map(|v| {
                v.trim().parse::<u32>().with_context(|| format!("{name}={v:?} is not a count"))
            })
            .transpose()
    };
    if let (Some(id), Some(count)) = (num("SLURM_ARRAY_TASK_ID")?, num("SLURM_ARRAY_TASK_COUNT")?) {
        let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let index =
            id.checked_sub(min).context("SLURM_ARRAY_TASK_ID below SLURM_ARRAY_TASK_MIN")?;
        if count == 0 || index >= count {
            bail!("Slurm task {id} (min {min}) is not one of {count} array tasks");
        }
        return Ok(Shard { index, count });
    }
    if let Some(index) = num("JOB_COMPLETION_INDEX")? {
        let Some(count) = args.shard_count else {
            bail!("JOB_COMPLETION_INDEX is set: pass --shard-count N (the Job's completions)");
        };
        if index >= count {
            bail!("JOB_COMPLETION_INDEX={index} is not below --shard-count {count}");
        }
        return Ok(Shard { index, count });
    }
    if args.shard_count.is_some() {
        bail!("--shard-count needs JOB_COMPLETION_INDEX (or use --shard I/N)");
    }
    Ok(Shard { index: 0, count: 1 })
}

fn is_mesh(p: &Path) -> bool {
    let name = p.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    [".obj", ".ply", ".gltf", ".glb"].iter().any(|e| name.ends_with(e))
        && !name.ends_with(".tess.glb")
}

/// The meshes of LIST, in its order.
fn read_list(list: &Path) -> Result<Vec<PathBuf>> {
    if list.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(list)
            .with_context(|| format!("{}: cannot list the folder", list.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_mesh(p))
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("{}: no mesh files (.obj, .ply, .gltf, .glb, .gz) in the folder", list.display());
        }
        return Ok(files);
    }
    let text = std::fs::read_to_string(list)
        .with_context(|| format!("{}: cannot read the list", list.display()))?;
    let base = list.parent().unwrap_or(Path::new(""));
    let files: Vec<PathBuf> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| if Path::new(l).is_absolute() { PathBuf::from(l) } else { base.join(l) })
        .collect();
    if files.is_empty() {
        bail!("{}: the list names no mesh", list.display());
    }
    Ok(files)
}

/// One output folder name per mesh: the file stem, with `-2`, `-3`… for a
/// stem seen before in the list (the same on every shard).
fn folder_names(files: &[PathBuf]) -> Vec<String> {
    let mut seen: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    files
        .iter()
        .map(|f| {
            let stem = crate::build::stem(f);
            let n = seen.entry(stem.clone()).or_insert(0);
            *n += 1;
            if *n == 1 { stem } else { format!("{stem}-{n}") }
        })
        .collect()
}

/// What happened to one mesh.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Built now.
    Ok,
    /// Complete from an earlier run.
    Skipped,
    /// The build failed.
    Failed,
}

/// One mesh of the summary.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Entry {
    /// Position in the list.
    pub index: usize,
    /// The mesh as listed.
    pub input: String,
    /// Its output folder, relative to the batch's.
    pub folder: String,
    /// What happened.
    pub status: Status,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Wall seconds of this run's build (0 when skipped).
    pub seconds: f64,
    /// From report.json, when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<Metrics>,
}

/// The figures of a built mesh, from its report.json.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Metrics {
    /// Base faces.
    pub base_faces: u64,
    /// Micro-faces.
    pub micro_faces: u64,
    /// Shell volume (normalized).
    pub shell_volume: f64,
    /// `.bary` bytes.
    pub bary_bytes: u64,
    /// PSNR of the evaluation (absent with `--no-eval`).
    pub psnr: Option<f64>,
    /// Build time recorded by the build.
    pub build_seconds: f64,
}

/// A run's summary file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    /// The shard of this run (`0/1` for a whole batch or a merge).
    pub shard: Shard,
    /// Meshes in the whole list.
    pub list_meshes: usize,
    /// This run's meshes, in list order.
    pub meshes: Vec<Entry>,
    /// Counts.
    pub ok: usize,
    /// Counts.
    pub skipped: usize,
    /// Counts.
    pub failed: usize,
}

impl Summary {
    fn new(shard: Shard, list_meshes: usize, mut meshes: Vec<Entry>) -> Self {
        meshes.sort_by_key(|e| e.index);
        let count = |s: Status| meshes.iter().filter(|e| e.status == s).count();
        let (ok, skipped, failed) =
            (count(Status::Ok), count(Status::Skipped), count(Status::Failed));
        Self { shard, list_meshes, meshes, ok, skipped, failed }
    }

    fn markdown(&self) -> String {
        let mut s = format!(
            "# umesh batch summary (shard {}/{})\n\n{} ok, {} skipped (already complete), {} failed, of {} meshes here ({} in the list).\n\n| # | mesh | status | seconds | base faces | micro-faces | PSNR (dB) | shell volume | .bary bytes | error |\n|---:|---|---|---:|---:|---:|---:|---:|---:|---|\n",
            self.shard.index,
            self.shard.count,
            self.ok,
            self.skipped,
            self.failed,
            self.meshes.len(),
            self.list_meshes
        );
        for e in &self.meshes {
            let m = e.metrics.clone().unwrap_or_default();
            let has = e.metrics.is_some();
            let num = |x: String| if has { x } else { "–".into() };
            s.push_str(&format!(
                "| {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} |\n",
                e.index,
                e.input.replace('|', "\\|"),
                match e.status {
                    Status::Ok => "ok",
                    Status::Skipped => "skipped",
                    Status::Failed => "failed",
                },
                e.seconds,
                num(m.base_faces.to_string()),
                num(m.micro_faces.to_string()),
                m.psnr.map_or("–".into(), |p| format!("{p:.2}")),
                num(format!("{:.3e}", m.shell_volume)),
                num(m.bary_bytes.to_string()),
                e.error.as_deref().unwrap_or("").replace('|', "\\|").replace('\n', " "),
            ));
        }
        s
    }

    fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        let json = serde_json::to_vec_pretty(self)?;
        umesh_io::write_atomic(&dir.join(format!("{stem}.json")), Overwrite::Yes, |w| {
            w.write_all(&json)
        })?;
        let md = self.markdown();
        umesh_io::write_atomic(&dir.join(format!("{stem}.md")), Overwrite::Yes, |w| {
            w.write_all(md.as_bytes())
        })?;
        Ok(())
    }
}

/// The metrics of a complete output folder, or `None` when it is not
/// complete (no report.json, or a file it lists is missing).
fn complete(dir: &Path) -> Option<Metrics> {
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).ok()?).ok()?;
    let files = report.get("files")?.as_array()?;
    if !files.iter().all(|f| f.as_str().is_some_and(|f| dir.join(f).is_file())) {
        return None;
    }
    let u = |k: &[&str]| {
        k.iter().try_fold(&report, |v, k| v.get(k)).and_then(serde_json::Value::as_u64).unwrap_or(0)
    };
    Some(Metrics {
        base_faces: u(&["counts", "base_faces"]),
        micro_faces: u(&["counts", "micro_faces"]),
        shell_volume: report.get("shell_volume").and_then(|v| v.as_f64()).unwrap_or(f64::NAN),
        bary_bytes: u(&["sizes_bytes", "bary"]),
        psnr: report.get("evaluation").and_then(|e| e.get("psnr")).and_then(|v| v.as_f64()),
        build_seconds: report
            .get("timings")
            .and_then(|t| t.as_array())
            .and_then(|t| t.last())
            .and_then(|t| t.get("seconds"))
            .and_then(|v| v.as_f64())
            .unwrap_or(0.0),
    })
}

/// Removes what a killed build left in its output folder (its staging
/// folder and temporary files, `.NAME.PID.tmp`): the folder belongs to
/// this mesh and this shard alone.
fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.ends_with(".tmp") {
            let p = e.path();
            let _ = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        }
    }
}

fn shard_stem(shard: Shard) -> String {
    if shard.count == 1 {
        "summary".into()
    } else {
        format!("summary-shard-{}-of-{}", shard.index, shard.count)
    }
}

pub fn run(args: &BatchArgs) -> Result<bool> {
    if let Some(dir) = &args.merge {
        return merge(dir);
    }
    let (Some(list), Some(out)) = (&args.list, &args.output) else {
        bail!("umesh batch needs LIST and -o DIR (or --merge DIR)");
    };
    let shard = shard_of(args, &|k| std::env::var(k).ok())?;
    let files = read_list(list)?;
    let names = folder_names(&files);
    if args.options.checkpoint_every.is_some()
        && args.options.method != crate::build::MethodArg::Diff
    {
        bail!("--checkpoint-every is an option of --method diff");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::watch_temporaries(out);
    let mine: Vec<usize> =
        (0..files.len()).filter(|k| k % shard.count as usize == shard.index as usize).collect();
    let stem = shard_stem(shard);
    let mut entries: Vec<Entry> = Vec::new();
    eprintln!(
        "umesh batch: {} of {} meshes (shard {}/{}) into {}",
        mine.len(),
        files.len(),
        shard.index,
        shard.count,
        out.display()
    );
    for (n, &k) in mine.iter().enumerate() {
        let (file, folder) = (&files[k], &names[k]);
        let dir = out.join(folder);
        let input = file.display().to_string();
        let t = Instant::now();
        let (status, error, seconds, metrics) = if let Some(m) = complete(&dir) {
            eprintln!("[{}/{}] {input}: complete, skipped", n + 1, mine.len());
            (Status::Skipped, None, 0.0, Some(m))
        } else {
            eprintln!("[{}/{}] {input}", n + 1, mine.len());
            remove_stale_temporaries(&dir);
            // A checkpoint left by a killed diff build is resumed.
            let resume = (args.options.checkpoint_every.is_some()
                && crate::build::checkpoint_path(&dir).is_file())
            .then(|| dir.clone());
            let build = crate::build::BuildArgs {
                input: Some(file.clone()),
                output: dir.clone(),
                name: None,
                resume,
                force: true,
                options: args.options.clone(),
            };
            let result =
                std::panic::catch_unwind(|| crate::build::run(&build)).unwrap_or_else(|_| {
                    Err(anyhow::anyhow!("the build panicked (a bug: please report it)"))
                });
            let seconds = t.elapsed().as_secs_f64();
            match result {
                Ok(()) => (Status::Ok, None, seconds, complete(&dir)),
                Err(e) => {
                    eprintln!("umesh batch: {e:#}");
                    (Status::Failed, Some(format!("{e:#}")), seconds, None)
                }
            }
        };
        let entry =
            Entry { index: k, input, folder: folder.clone(), status, error, seconds, metrics };
        entries.push(entry);
        Summary::new(shard, files.len(), entries.clone()).write(out, &stem)?;
    }
    let summary = Summary::new(shard, files.len(), entries);
    summary.write(out, &stem)?;
    println!(
        "{}: {} ok, {} skipped, {} failed ({}.json, {}.md)",
        out.display(),
        summary.ok,
        summary.skipped,
        summary.failed,
        stem,
        stem
    );
    Ok(summary.failed == 0)
}

/// Joins `dir/summary-shard-*-of-N.json` into `dir/summary.{json,md}`.
fn merge(dir: &Path) -> Result<bool> {
    let mut shards: Vec<Summary> = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))? {
        let p = e?.path();
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.starts_with("summary-shard-") && name.ends_with(".json") {
            let s: Summary = serde_json::from_slice(&std::fs::read(&p)?)
                .with_context(|| format!("{}: not a umesh batch summary", p.display()))?;
            shards.push(s);
        }
    }
    let Some(first) = shards.first() else {
        bail!("{}: no summary-shard-*.json to merge", dir.display());
    };
    let (count, list) = (first.shard.count, first.list_meshes);
    if let Some(s) = shards.iter().find(|s| s.shard.count != count || s.list_meshes != list) {
        bail!(
            "{}: shard {}/{} of a {}-mesh list does not belong with shard {}/{} of a {}-mesh list",
            dir.display(),
            s.shard.index,
            s.shard.count,
            s.list_meshes,
            first.shard.index,
            count,
            list
        );
    }
    let mut missing: Vec<u32> =
        (0..count).filter(|i| !shards.iter().any(|s| s.shard.index == *i)).collect();
    missing.sort_unstable();
    let mut entries: Vec<Entry> = shards.into_iter().flat_map(|s| s.meshes).collect();
    entries.sort_by_key(|e| e.index);
    entries.dedup_by_key(|e| e.index);
    let summary = Summary::new(Shard { index: 0, count: 1 }, list, entries);
    summary.write(dir, "summary")?;
    println!(
        "{}: {} of {} meshes: {} ok, {} skipped, {} failed (summary.json, summary.md)",
        dir.display(),
        summary.meshes.len(),
        list,
        summary.ok,
        summary.skipped,
        summary.failed
    );
    if !missing.is_empty() {
        eprintln!("umesh batch: no summary from shard(s) {missing:?} of {count}");
    }
    Ok(summary.failed == 0 && missing.is_empty() && summary.meshes.len() == list)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(shard: Option<Shard>, shard_count: Option<u32>) -> BatchArgs {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            b: BatchArgs,
        }
        let mut a = Cli::parse_from(["batch", "list.txt", "-o", "out"]).b;
        a.shard = shard;
        a.shard_count = shard_count;
        a
    }

    #[test]
    fn shards_parse_and_validate() {
        assert_eq!(parse_shard("1/4"), Ok(Shard { index: 1, count: 4 }));
        assert!(parse_shard("4/4").is_err());
        assert!(parse_shard("0/0").is_err());
        assert!(parse_shard("x").is_err());
    }

    #[test]
    fn the_shard_comes_from_slurm_or_kubernetes() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        let none = env(&[]);
        assert_eq!(shard_of(&args(None, None), &none).unwrap(), Shard { index: 0, count: 1 });
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        assert_eq!(shard_of(&args(None, None), &slurm).unwrap(), Shard { index: 2, count: 4 });
        // The flag wins over the environment.
        let flag = Shard { index: 0, count: 2 };
        assert_eq!(shard_of(&args(Some(flag), None), &slurm).unwrap(), flag);
        let k8s = env(&[("JOB_COMPLETION_INDEX", "1")]);
        assert_eq!(shard_of(&args(None, Some(3)), &k8s).unwrap(), Shard { index: 1, count: 3 });
        assert!(shard_of(&args(None, None), &k8s).is_err(), "the count is needed");
        assert!(shard_of(&args(None, Some(1)), &k8s).is_err(), "index 1 of 1");
        assert!(shard_of(&args(None, Some(2)), &none).is_err(), "a count without an index");
    }

    #[test]
    fn repeated_stems_get_distinct_folders() {
        let files = ["a/x.obj", "b/x.ply", "y.obj", "c/x.obj.gz"].map(PathBuf::from);
        assert_eq!(folder_names(&files), ["x", "x-2", "y", "x-3"]);
        assert!(is_mesh(Path::new("a.OBJ")) && is_mesh(Path::new("a.ply.gz")));
        assert!(!is_mesh(Path::new("a.tess.glb")) && !is_mesh(Path::new("notes.txt")));
    }
}
