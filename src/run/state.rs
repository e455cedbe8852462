//! Relaxed states out and back in: `fibernet run --save-state FILE [--save-steps]` and
//! `fibernet run --start-from FILE`.
//!
//! A state file is one JSON object:
//!
//! ```json
//! {"format": "fibernet-state", "version": 1,
//!  "network": {"n_nodes": 2198, "n_bonds": 3749, "n_triplets": 2013, "steps": 10,
//!              "rules": "paper", "scene": {...the record's scene keys...}},
//!  "states": [{"step": 10, "u": [[ux, uy], ...], "x": [[x, y], ...]}]}
//! ```
//!
//! `states` holds the state after the last protocol step, or after every step with
//! `--save-steps`, in step order. `u` are the displacements of the network's nodes from their
//! reference positions and `x` = reference + u, both in the node order of the network
//! (`fibernet export` writes the same network with the same order), in lattice spacings; floats
//! round-trip exactly. `--start-from` takes the last entry: the protocol resumes at its step
//! (a converged state costs no iteration there) and goes on to the last step, so a converged
//! final state restarted gives the same record with zero iterations. The file must describe the
//! network it is applied to (node, bond and hinge counts and protocol steps); an error names the
//! first key that does not fit.

use crate::model::network::Network;
use serde_json::{json, Value};

/// One saved state: the protocol step it was taken after and the displacements (flat,
/// [ux0, uy0, ux1, ...]); read from a file, also the state of the step before where the file
/// holds it (`prev`: a run resumed from it goes on exactly as the uninterrupted one under
/// step-control rule 4, whose quadratic predictor needs it).
#[derive(Clone, Debug, PartialEq)]
pub struct Saved {
    pub step: u32,
    pub u: Vec<f64>,
    pub prev: Option<Vec<f64>>,
}

/// Writes the state file of `net` with `states` (in step order).
pub fn to_json(net: &Network, scene: Option<&Value>, states: &[Saved]) -> String {
    let pairs = |v: &[f64]| -> Vec<[f64; 2]> { v.chunks_exact(2).map(|c| [c[0], c[1]]).collect() };
    let states: Vec<Value> = states
        .iter()
        .map(|s| {
            let x: Vec<f64> = net
                .nodes
                .iter()
                .enumerate()
                .flat_map(|(i, p)| [p[0] + s.u[2 * i], p[1] + s.u[2 * i + 1]])
                .collect();
            json!({"step": s.step, "u": pairs(&s.u), "x": pairs(&x)})
        })
        .collect();
    let v = json!({
        "format": "fibernet-state",
        "version": 1,
        "network": {
            "n_nodes": net.nodes.len(),
            "n_bonds": net.bonds.len(),
            "n_triplets": net.triplets.len(),
            "steps": net.steps,
            "rules": net.rules,
            "scene": scene,
        },
        "states": states,
    });
    serde_json::to_string(&v).expect("a state always serialises")
}

fn bad(msg: impl Into<String>) -> String {
    msg.into()
}

/// Reads a state file for `net` and returns its last state. The error names the key.
pub fn from_json(text: &str, net: &Network) -> Result<Saved, String> {
    let v: Value =
        serde_json::from_str(text).map_err(|e| bad(format!("not a state file (JSON: {e})")))?;
    if v.get("format").and_then(Value::as_str) != Some("fibernet-state") {
        return Err(bad(
            "key \"format\" must be \"fibernet-state\" (write one with `fibernet run --save-state`)",
        ));
    }
    match v.get("version").and_then(Value::as_u64) {
        Some(1) => {}
        other => {
            return Err(bad(format!(
                "key \"version\" = {other:?}: this fibernet reads version 1"
            )))
        }
    }
    let nw = v
        .get("network")
        .ok_or_else(|| bad("missing key \"network\""))?;
    for (key, want) in [
        ("n_nodes", net.nodes.len() as u64),
        ("n_bonds", net.bonds.len() as u64),
        ("n_triplets", net.triplets.len() as u64),
        ("steps", net.steps as u64),
    ] {
        let got = nw.get(key).and_then(Value::as_u64);
        if got != Some(want) {
            return Err(bad(format!(
                "network.{key} = {}: the network being run has {want} (a state of another network?)",
                got.map_or("missing".into(), |g| g.to_string())
            )));
        }
    }
    let states = v
        .get("states")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("key \"states\" must be a list"))?;
    let k = states.len();
    let last = states
        .last()
        .ok_or_else(|| bad("key \"states\" is empty"))?;
    let step = match last.get("step").and_then(Value::as_u64) {
        Some(s) if s >= 1 && s <= net.steps as u64 => s as u32,
        s => {
            return Err(bad(format!(
                "states[{}].step = {s:?} must be a protocol step in 1..={}",
                k - 1,
                net.steps
            )))
        }
    };
    let flat = displacements(last, k - 1, net)?;
    // The state of the step before, where the file holds it.
    let prev = match k.checked_sub(2).map(|i| (i, &states[i])) {
        Some((i, st)) if st.get("step").and_then(Value::as_u64) == Some(step as u64 - 1) => {
            Some(displacements(st, i, net)?)
        }
        _ => None,
    };
    Ok(Saved {
        step,
        u: flat,
        prev,
    })
}

/// The displacements of `states[at]` (`st`) of a state file of `net`, flat.
fn displacements(st: &Value, at: usize, net: &Network) -> Result<Vec<f64>, String> {
    let u = st
        .get("u")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(format!("states[{at}].u must be a list of [ux, uy]")))?;
    if u.len() != net.nodes.len() {
        return Err(bad(format!(
            "states[{at}].u has {} nodes; the network has {}",
            u.len(),
            net.nodes.len()
        )));
    }
    let mut flat = Vec::with_capacity(2 * u.len());
    for (i, p) in u.iter().enumerate() {
        let xy = p.as_array().filter(|a| a.len() == 2).and_then(|a| {
            let x = a[0].as_f64()?;
            let y = a[1].as_f64()?;
            (x.is_finite() && y.is_finite()).then_some([x, y])
        });
        let [x, y] = xy.ok_or_else(|| {
            bad(format!(
                "states[{at}].u[{i}] = {p} must be two finite numbers"
            ))
        })?;
        flat.extend([x, y]);
    }
    // Clamped nodes do not move.
    for &i in &net.fixed {
        let i = i as usize;
        if flat[2 * i] != 0.0 || flat[2 * i + 1] != 0.0 {
            return Err(bad(format!("states[{at}].u[{i}] moves a clamped node")));
        }
    }
    Ok(flat)
}
