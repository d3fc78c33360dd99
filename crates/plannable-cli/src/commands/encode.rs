//! `plannable encode`.

use crate::exit::{CliResult, UsageError, WithContext};
use crate::progress;
use clap::{Args, ValueEnum};
use plannable_data::latents::LatentDtype;
use plannable_encoders::stage::{encode_dataset, EncodeConfig, LatentSource};
use plannable_encoders::{zoo, Encoder, Precision, TokenSpec};
use std::path::PathBuf;

/// Storage precision of the cache.
#[derive(Clone, Copy, ValueEnum)]
enum DtypeArg {
    /// 32-bit floats.
    F32,
    /// 16-bit floats.
    F16,
}

/// Arguments of `plannable encode`.
#[derive(Args)]
pub struct EncodeArgs {
    /// The encoder: `thumbnail` (the built-in weight-free default, not
    /// pretrained: the last frame at 8x8 RGB as one 192-d token, which keeps
    /// where things are), `pixels` (built-in, weight-free: an 8x8 grid of
    /// 4x4-pixel patches of two frames, for grid tokens such as 2x4x4), `dinov2`
    /// (with or without registers, by its config.json), `vjepa2`, `vjepa2.1`,
    /// `videomaev2` or `videoprism` (the last three from `plannable
    /// convert-weights` folders); or `state` / `state:obs`, the perfect-
    /// perception control: the simulator's privileged 7-d state (or full
    /// 39-d observation) as the latent, read from the dataset, not an encoder.
    #[arg(long, default_value = "thumbnail")]
    encoder: String,
    /// The encoder's weights (a Hugging Face folder or a safetensors file).
    #[arg(long, value_name = "PATH")]
    weights: Option<PathBuf>,
    /// The dataset: one plannable collected, or any LeRobot dataset
    /// (codebase v2.0, v2.1 or v3.0; image or video features).
    #[arg(long, value_name = "DIR")]
    dataset: PathBuf,
    /// The camera (image or video feature) to encode; default: the
    /// dataset's first (`plannable inspect` lists them).
    #[arg(long, value_name = "KEY")]
    camera: Option<String>,
    /// The episodes to encode, e.g. `0-99` or `0,3,7-9`; default: all.
    #[arg(long, value_name = "LIST", value_parser = episode_list)]
    episodes: Option<Vec<u64>>,
    /// The latent cache folder (created, or resumed if it holds this encoding).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Token reduction: `pooled` (one vector per state) or a grid `TxHxW` that
    /// divides the encoder's (e.g. 2x4x4).
    #[arg(long, default_value_t = TokenSpec::Pooled)]
    tokens: TokenSpec,
    /// Storage precision of the latents.
    #[arg(long, value_enum, default_value = "f32")]
    dtype: DtypeArg,
    /// Arithmetic of the ViT encoders' blocks: `fp32`, or `bf16` (matmuls
    /// and attention in bfloat16; layer norms, softmax and outputs in f32;
    /// token cosine to fp32 >= 0.999 on the parity fixtures). Latents are
    /// stored as --dtype says either way; the manifest's preprocessing
    /// records bf16. Fast where the CPU has AMX-BF16 or AVX512-BF16
    /// (`plannable doctor` says), and on CUDA.
    #[arg(long, default_value_t = Precision::Fp32)]
    precision: Precision,
    /// Histories per encoder call.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Sets `encoder`'s precision; bf16 is refused for encoders without
/// transformer blocks (the weight-free ones).
pub(crate) fn apply_precision(encoder: &mut dyn Encoder, precision: Precision) -> CliResult {
    if encoder.set_precision(precision) {
        Ok(())
    } else {
        Err(UsageError(format!(
            "--precision {precision}: `{}` has no transformer blocks (only fp32 applies)",
            encoder.name()
        ))
        .into())
    }
}

/// The manifest's preprocessing text: the encoder's, with the precision
/// appended where it is not fp32 (so fp32 caches keep their text and resume).
pub(crate) fn preprocessing_text(preprocessing: &str, precision: Precision) -> String {
    match precision {
        Precision::Fp32 => preprocessing.to_string(),
        Precision::Bf16 => format!(
            "{preprocessing}; compute bf16 (matmuls and attention in bf16; layer norms, softmax, residual stream and outputs in f32)"
        ),
    }
}

/// `0-99` or `0,3,7-9`: episode indices and inclusive ranges.
fn episode_list(text: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("expected episode indices like 0-99 or 0,3,7-9, got `{text}`");
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (
                    a.trim().parse().map_err(|_| bad())?,
                    b.trim().parse().map_err(|_| bad())?,
                );
                if a > b {
                    return Err(bad());
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().map_err(|_| bad())?),
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Encodes and reports where the cache went.
pub fn run(args: EncodeArgs) -> CliResult {
    let device = plannable_model::parse_device(&args.device).context("--device")?;
    let mut source = zoo::load_source(&args.encoder, args.weights.as_deref(), device)?;
    match &mut source {
        zoo::Source::Encoder(loaded) => apply_precision(loaded.encoder.as_mut(), args.precision)?,
        zoo::Source::State(_) if args.precision != Precision::Fp32 => {
            return Err(UsageError(format!(
                "--precision {}: `{}` is the simulator's state, not an encoder",
                args.precision, args.encoder
            ))
            .into())
        }
        zoo::Source::State(_) => {}
    }
    let cfg = EncodeConfig {
        tokens: args.tokens,
        dtype: match args.dtype {
            DtypeArg::F32 => LatentDtype::F32,
            DtypeArg::F16 => LatentDtype::F16,
        },
        batch: args.batch,
        device,
        weights_sha256: source.weights_sha256(),
        preprocessing: preprocessing_text(source.preprocessing(), args.precision),
        camera: args.camera.clone(),
        episodes: args.episodes.clone(),
    };
    match source.latent_source() {
        LatentSource::Encoder(e) if zoo::is_weight_free(e.name()) => eprintln!(
            "note: `{}` is a built-in weight-free encoder, not a pretrained one",
            e.name()
        ),
        LatentSource::State(_) => eprintln!(
            "note: `{}` latents are the simulator's privileged state (the perfect-perception control), not an encoder",
            args.encoder
        ),
        LatentSource::Encoder(_) => {}
    }
    let bar = progress::bar(0, "encode");
    let (cache, report) = encode_dataset(
        source.latent_source(),
        &args.dataset,
        &args.out,
        &cfg,
        |done, total, fps| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.set_message(format!("{fps:.0} frames/s"));
        },
    )?;
    bar.finish_and_clear();
    println!(
        "encoded {} states of {} episodes ({} already cached) with {} ({} tokens x {} per state) in {:.1} s ({:.0} frames/s)",
        report.states,
        report.episodes - report.skipped,
        report.skipped,
        cache.manifest.encoder,
        cache.manifest.tokens_per_state,
        cache.manifest.dim,
        report.seconds,
        report.frames as f64 / report.seconds.max(1e-9)
    );
    let val = cache
        .index
        .iter()
        .filter(|e| e.split == plannable_data::latents::Split::Validation)
        .count();
    println!(
        "split: {} train, {val} validation episodes; cache in {}",
        cache.index.len() - val,
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{apply_precision, episode_list, preprocessing_text, Precision};

    #[test]
    fn bf16_is_recorded_in_the_preprocessing_and_fp32_text_is_unchanged() {
        assert_eq!(
            preprocessing_text("16 frames", Precision::Fp32),
            "16 frames"
        );
        let bf16 = preprocessing_text("16 frames", Precision::Bf16);
        assert!(bf16.starts_with("16 frames; compute bf16 ("), "{bf16}");
        let mut pixels = plannable_encoders::Pixels;
        assert!(apply_precision(&mut pixels, Precision::Fp32).is_ok());
        let err = apply_precision(&mut pixels, Precision::Bf16).unwrap_err();
        assert!(
            err.message().contains("no transformer blocks"),
            "{}",
            err.message()
        );
    }

    #[test]
    fn episode_lists_read_indices_and_ranges() {
        assert_eq!(episode_list("0-3"), Ok(vec![0, 1, 2, 3]));
        assert_eq!(episode_list("7, 0,3-4,3"), Ok(vec![0, 3, 4, 7]));
        for bad in ["", "a", "3-1", "1-", "-2"] {
            assert!(episode_list(bad).is_err(), "{bad}");
        }
    }
}
