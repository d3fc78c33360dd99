//! `plannable serve-policy`: the built-in proposal policy behind openpi's
//! websocket protocol (on 127.0.0.1 unless --host says otherwise).

use crate::commands::plan::ObservationKeyArgs;
use crate::exit::{CliResult, WithContext};
use clap::Args;
use plannable_openpi::{bind, serve, ServerLimits};
use plannable_policy::serve::ServedPolicy;
use plannable_policy::LocalPolicy;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;

/// Arguments of `plannable serve-policy`.
#[derive(Args)]
pub struct ServePolicyArgs {
    /// The built-in policy folder (written by `plannable train-policy`).
    #[arg(long, value_name = "DIR")]
    checkpoint: PathBuf,
    /// The address to listen on (openpi's own server listens on every
    /// interface, 0.0.0.0; this one only on loopback unless told).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The port (0: any free one, printed).
    #[arg(long, default_value_t = plannable_openpi::DEFAULT_PORT)]
    port: u16,
    /// Largest request accepted, in MiB (larger ones get an error frame).
    #[arg(long, value_name = "MIB", default_value_t = 32)]
    max_message_mib: usize,
    /// Seed of the noise drawn for requests that bring none.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    keys: ObservationKeyArgs,
}

/// Serves until killed.
pub fn run(args: ServePolicyArgs) -> CliResult {
    let policy = LocalPolicy::open(&args.checkpoint, tch::Device::Cpu).context("--checkpoint")?;
    let sha = policy.loaded().weights_sha256.clone();
    let served = ServedPolicy::new(policy, args.keys.keys(), args.seed);
    let listener = bind(&args.host, args.port).context(format!(
        "--host {} --port {}: cannot listen",
        args.host, args.port
    ))?;
    let addr = listener.local_addr().context("the listening socket")?;
    println!(
        "serving the built-in policy {} ({}) on ws://{addr} (openpi protocol; GET /healthz)",
        args.checkpoint.display(),
        &sha[..12]
    );
    std::io::stdout().flush().ok();
    let limits = ServerLimits {
        max_message_bytes: args.max_message_mib << 20,
    };
    serve(listener, Arc::new(served), limits).context("the policy server")?;
    Ok(())
}
