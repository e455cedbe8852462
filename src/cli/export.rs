//! `fibernet export`: a realization's network as JSON (`netjson`).

use super::bad_input;
use super::scene::SceneArgs;
use anyhow::{Context, Result};
use fibernet::model::netjson;
use fibernet::model::network::Network;
use std::process::ExitCode;

/// Builds the scene of `scene` and writes its network to `out` ("-": standard output).
pub(crate) fn cmd_export(scene: &SceneArgs, out: &str) -> Result<ExitCode> {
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
        println!("{text}");
    } else {
        fibernet::io::write(std::path::Path::new(out), (text + "\n").as_bytes())
            .with_context(|| format!("writing {out}"))?;
    }
    Ok(ExitCode::SUCCESS)
}
