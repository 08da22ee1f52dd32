//! `cfra import`: a PyTorch checkpoint (zip or legacy format, a state dict or a whole pickled module)
//! to safetensors, read without running it (`cfra::torch_file`), its names mapped to ours and its
//! architecture recognised where it is a known network's (`cfra::loader::published`).

use cfra::loader::published;
use cfra::torch_file;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// The PyTorch file (`torch.save` output, either format).
    file: PathBuf,
    /// Where to write the tensors (safetensors, PyTorch's parameter names).
    #[command(flatten)]
    out: super::flags::OutputArgs,
    /// Print the tensors and classes as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ImportArgs) -> anyhow::Result<ExitCode> {
    cfra::output::check_file_free(&args.out.output, args.out.overwrite)?;
    if args.out.output.canonicalize().ok() == args.file.canonicalize().ok()
        && args.out.output.exists()
    {
        anyhow::bail!("-o {} is the input file", args.out.output.display());
    }
    let mut file = torch_file::read(&args.file)?;
    file.tensors = published::map_names(file.tensors);
    let shapes = file
        .tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.shape.clone()))
        .collect();
    let recognised = published::recognise(&shapes);
    torch_file::write_safetensors(&args.out.output, &file)?;
    let parameters: usize = file
        .tensors
        .values()
        .map(|t| t.shape.iter().product::<usize>())
        .sum();
    if args.json {
        let tensors: serde_json::Map<String, serde_json::Value> = file
            .tensors
            .iter()
            .map(|(k, t)| (k.clone(), serde_json::json!(t.shape)))
            .collect();
        super::print_json(&serde_json::json!({
            "format": file.format,
            "arch": recognised.map(|(arch, _)| arch.name()),
            "input_channels": recognised.map(|(_, channels)| channels),
            "output": args.out.output,
            "tensors": tensors,
            "classes": file.classes,
            "elements": parameters,
        }))?;
    } else {
        println!(
            "{}: {} format, {} tensors, {} elements{}, {} -> {}",
            args.file.display(),
            file.format,
            file.tensors.len(),
            parameters,
            file.classes
                .get("")
                .map(|c| format!(", a pickled {c}"))
                .unwrap_or_default(),
            match recognised {
                Some((arch, channels)) =>
                    format!("{} weights ({channels} input channels)", arch.title()),
                None => "not a network cfra knows".into(),
            },
            args.out.output.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
