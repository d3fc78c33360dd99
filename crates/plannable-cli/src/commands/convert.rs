//! `plannable convert-weights`: an official checkpoint into the folder an
//! encoder loads, then loaded once by the Rust loader as a check.

use crate::exit::CliResult;
use clap::Args;
use plannable_encoders::convert::{convert_weights, Conversion};
use plannable_encoders::python_tools::PythonTools;
use plannable_sim::PythonEnv;
use std::path::{Path, PathBuf};

/// Arguments of `plannable convert-weights`.
#[derive(Args)]
pub struct ConvertArgs {
    /// The encoder: `videomaev2` (an OpenGVLab/VideoMAEv2 .pth), `vjepa2.1`
    /// (a facebookresearch/vjepa2 V-JEPA 2.1 .pt), `vjepa2-ac` (the V-JEPA
    /// 2-AC world model's vjepa2-ac-vitg.pt: encoder and predictor) or
    /// `videoprism` (a google-deepmind/videoprism Flax .npz).
    #[arg(long)]
    encoder: String,
    /// The official checkpoint file.
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// The folder to write (config.json + model.safetensors, and
    /// predictor.safetensors for vjepa2-ac), for `--weights`.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Attention heads, for a model width that is not a released size.
    #[arg(long)]
    num_heads: Option<u32>,
    /// Input size in pixels, if not the released one (224 VideoMAEv2, 384 V-JEPA 2.1, 256 V-JEPA 2-AC).
    #[arg(long)]
    image_size: Option<u32>,
    /// V-JEPA 2.1: the checkpoint entry with the encoder (default: ema_encoder, else target_encoder).
    #[arg(long)]
    key: Option<String>,
    /// Unpickle a checkpoint that holds more than tensors; only for files you trust.
    #[arg(long)]
    allow_pickle: bool,
}

/// Converts with the virtualenv's Python and checks the result loads.
pub fn run(venv: Option<&Path>, args: ConvertArgs) -> CliResult {
    let tools = PythonTools {
        python: PythonEnv::discover(venv)?.python,
        path: PythonEnv::source_root().join("python"),
    };
    let conversion = Conversion {
        encoder: args.encoder.clone(),
        input: args.input,
        out: args.out.clone(),
        num_heads: args.num_heads,
        image_size: args.image_size,
        key: args.key,
        allow_pickle: args.allow_pickle,
    };
    let summary = convert_weights(&tools, &conversion)?;
    println!("{summary}");
    let cpu = plannable_model::parse_device("cpu")?;
    let loaded = plannable_encoders::zoo::load(&args.encoder, Some(&args.out), cpu)?;
    let ([t, h, w], d) = loaded.encoder.output_shape();
    println!(
        "checked: {} loads from {} ({t}x{h}x{w} tokens of {d} per history); use --encoder {} --weights {}",
        loaded.encoder.name(),
        args.out.display(),
        args.encoder,
        args.out.display()
    );
    if args.encoder == "vjepa2-ac" {
        let predictor = plannable_encoders::Vjepa2AcPredictor::load(&args.out, cpu)
            .map_err(plannable_encoders::zoo::ZooError::from)?;
        let c = predictor.config();
        println!(
            "checked: the V-JEPA 2-AC predictor loads ({} blocks of {}, {} tokens per frame, up to {} frames)",
            c.depth,
            c.predictor_embed_dim,
            c.tokens_per_frame(),
            c.max_frames
        );
    }
    Ok(())
}
