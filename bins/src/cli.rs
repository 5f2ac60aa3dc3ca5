//! Flags that many tools share, declared once: each tool takes them with `#[command(flatten)]`,
//! so that a flag has one name, one help text and one default everywhere.

use clap::Args;
use std::path::PathBuf;

/// `--quiet`, which every tool accepts (also those that show no progress). Global, so that a
/// tool with subcommands takes it before or after the subcommand.
#[derive(Args, Debug, Clone, Copy, Default)]
pub struct QuietArg {
    /// No progress bar (every tool accepts it; some show none).
    #[arg(long, global = true)]
    pub quiet: bool,
}

/// `--materials M.json` of the tools that read one volume's materials.
#[derive(Args, Debug, Clone, Default)]
pub struct MaterialsArg {
    /// Materials file (reference JSON shape); default: thesis Table 3.1.
    #[arg(long, value_name = "M.json")]
    pub materials: Option<PathBuf>,
}

/// `--materials M.json` of the tools that read training sets, each of which names its own.
#[derive(Args, Debug, Clone, Default)]
pub struct SetMaterialsArg {
    /// Materials file for every set (default: the one each manifest names, or thesis Table 3.1).
    #[arg(long, value_name = "M.json")]
    pub materials: Option<PathBuf>,
}

/// `--seed N` of the tools whose random numbers all derive from one seed, 0 unless given.
#[derive(Args, Debug, Clone, Copy, Default)]
pub struct SeedArg {
    /// Seed of the random numbers.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub seed: u64,
}

/// Refuses `outputs` that are the same file as one of `inputs` (paths compared after
/// canonicalising, an output that does not exist yet by its folder), so that a tool never
/// overwrites what it reads. The error names both paths.
pub fn refuse_output_over_input(outputs: &[&std::path::Path], inputs: &[&std::path::Path]) -> printvol::Result<()> {
    fn canonical(path: &std::path::Path) -> Option<PathBuf> {
        if let Ok(p) = std::fs::canonicalize(path) {
            return Some(p);
        }
        let name = path.file_name()?;
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        Some(std::fs::canonicalize(parent).ok()?.join(name))
    }
    for output in outputs {
        let Some(out) = canonical(output) else { continue };
        for input in inputs {
            if canonical(input).is_some_and(|i| i == out) {
                return Err(printvol::Error::invalid(format!(
                    "the output {} is the input {}: refusing to overwrite an input",
                    output.display(),
                    input.display()
                )));
            }
        }
    }
    Ok(())
}

/// `--shard i/n` of the tools that can do one slice of their work (issue 13 item 3).
#[derive(Args, Debug, Clone, Copy, Default)]
pub struct ShardArg {
    /// Do only shard i of n (0 <= i < n): the i-th of n contiguous, balanced slices of the rows;
    /// merge-shards joins the n outputs into what one run writes.
    #[arg(long, value_name = "i/n", value_parser = parse_shard)]
    pub shard: Option<printvol::io::shard::Shard>,
}

fn parse_shard(s: &str) -> Result<printvol::io::shard::Shard, String> {
    s.parse().map_err(|e: printvol::Error| e.to_string())
}
