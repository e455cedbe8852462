//! `fibernet export`: a realization's network as JSON (`netjson`).

use super::bad_input;
use super::scene::SceneArgs;
use anyhow::{Context, Result};
use clap::Args;
use fibernet::model::netjson;
use fibernet::model::network::Network;
use std::process::ExitCode;

#[derive(Args, Debug)]
pub(crate) struct ExportArgs {
    #[command(flatten)]
    pub(crate) scene: SceneArgs,
    /// Output file ("-" for standard output).
    #[arg(long, short, default_value = "-")]
    pub(crate) out: String,
}

/// Builds the scene of `a.scene` and writes its network to `a.out` ("-": standard output).
pub(crate) fn cmd_export(a: &ExportArgs) -> Result<ExitCode> {
    let (scene, out) = (&a.scene, a.out.as_str());
    let scene = match scene.scene() {
        Ok(s) => s,
        Err(e) => return Ok(bad_input(e)),
    };
    let net = match Network::build(&scene) {
        Ok(n) => n,
        Err(e) => return Ok(bad_input(e)),
    };
    let text = netjson::to_json(&net);
    if out == "-" {
        super::emit(&text);
    } else {
        fibernet::io::write(std::path::Path::new(out), (text + "\n").as_bytes())
            .with_context(|| format!("writing {out}"))?;
    }
    Ok(ExitCode::SUCCESS)
}
