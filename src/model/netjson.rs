//! Network files: the exchange format that lets users bring their own networks and lets any other
//! program relax the identical network.
//!
//! ```json
//! {"nodes": [[x, y], ...], "fixed": [i, ...], "bonds": [[i, j, rest, k], ...],
//!  "triplets": [[j, i, k, c], ...],
//!  "dipoles": [{"center": i, "outer": [...], "bonds": [...]}], "protocol": {"steps": 10}}
//! ```
//! E_bond = k/2 (|x_i - x_j| - rest)^2 and E_triplet = c (1 - cos(deflection)), i the middle
//! node. `nodes` are the reference positions; a bond whose `rest` differs from its initial length
//! is ramped linearly to `rest` over the protocol steps. Optional keys: `rules` (a rule set name,
//! `docs/rules.md`; `ring-dfar` and `sign-error` act on a file's network), `centre` (the node
//! whose final position is the reference of the ring-only D_far) and `ring` (the clamped nodes D_far
//! sums over under `ring-dfar`; default all clamped nodes). Extra keys are ignored; anything else
//! wrong is an error naming the key and index.

use crate::error::{Error, Result};
use crate::model::network::{Bond, BuildInfo, Dipole, Network, Triplet};
use crate::model::rules::Rules;
use serde_json::{json, Value};
use std::collections::HashSet;

fn bad(msg: impl Into<String>) -> Error {
    Error::NetworkJson(msg.into())
}

fn key<'a>(v: &'a Value, k: &str, at: &str) -> Result<&'a Value> {
    v.get(k)
        .ok_or_else(|| bad(format!("missing key \"{k}\"{at}")))
}

fn array<'a>(v: &'a Value, what: &str) -> Result<&'a Vec<Value>> {
    v.as_array()
        .ok_or_else(|| bad(format!("{what} must be an array")))
}

fn number(v: &Value, what: &str) -> Result<f64> {
    let x = v
        .as_f64()
        .ok_or_else(|| bad(format!("{what} must be a number, found {v}")))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(bad(format!("{what} must be finite, found {x}")))
    }
}

fn index(v: &Value, what: &str, n: usize) -> Result<u32> {
    let i = v.as_u64().ok_or_else(|| {
        bad(format!(
            "{what} must be a node index (integer >= 0), found {v}"
        ))
    })?;
    if (i as usize) < n {
        Ok(i as u32)
    } else {
        Err(bad(format!(
            "{what} = {i} is out of range: there are {n} nodes (0..={})",
            n.saturating_sub(1)
        )))
    }
}

fn tuple<'a>(v: &'a Value, what: &str, len: usize) -> Result<&'a Vec<Value>> {
    let a = array(v, what)?;
    if a.len() == len {
        Ok(a)
    } else {
        Err(bad(format!(
            "{what} must have {len} entries, found {}",
            a.len()
        )))
    }
}

/// Reads a network from JSON text: the required keys `nodes`, `fixed`, `bonds`, then the
/// optional ones, each checked against what came before.
pub fn from_json(text: &str) -> Result<Network> {
    let v: Value = serde_json::from_str(text).map_err(|e| bad(format!("not valid JSON: {e}")))?;
    let nodes = read_nodes(&v)?;
    let n = nodes.len();
    let fixed = read_fixed(&v, n)?;
    let bonds = read_bonds(&v, &nodes)?;
    let triplets = match v.get("triplets") {
        None => Vec::new(),
        Some(t) => read_triplets(t, n)?,
    };
    let dipoles = match v.get("dipoles") {
        None => Vec::new(),
        Some(d) => read_dipoles(d, n, bonds.len())?,
    };
    let steps = match v.get("protocol") {
        None => 10,
        Some(p) => read_steps(p)?,
    };
    // Our own exports carry what the build dropped; other producers need not.
    let info = v
        .get("info")
        .and_then(|i| serde_json::from_value::<BuildInfo>(i.clone()).ok())
        .unwrap_or(BuildInfo {
            n_domain: n,
            ..BuildInfo::default()
        });
    // Rules that act on the solve and the observables (`ring-dfar`, `sign-error`) travel with
    // the network; the build rules are recorded for provenance only.
    let rules = match v.get("rules") {
        None => Rules::PAPER,
        Some(r) => r
            .as_str()
            .ok_or_else(|| bad(format!("rules = {r} must be a string such as \"paper\"")))
            .and_then(|s| Rules::parse(s).map_err(|e| bad(format!("key \"rules\": {e}"))))?,
    };
    let centre = match v.get("centre") {
        None | Some(Value::Null) => None,
        Some(c) => match c.as_u64() {
            Some(c) if (c as usize) < n => Some(c as u32),
            _ => return Err(bad(format!("centre = {c} must be a node index below {n}"))),
        },
    };
    let ring = match v.get("ring") {
        None | Some(Value::Null) => fixed.clone(),
        Some(r) => read_ring(r, &fixed)?,
    };
    Ok(Network {
        info,
        nodes,
        fixed,
        bonds,
        triplets,
        dipoles,
        steps,
        rules,
        centre,
        ring,
    })
}

/// `nodes`: a non-empty list of [x, y].
fn read_nodes(v: &Value) -> Result<Vec<[f64; 2]>> {
    let nodes: Vec<[f64; 2]> = array(key(v, "nodes", "")?, "\"nodes\"")?
        .iter()
        .enumerate()
        .map(|(n, p)| {
            let w = format!("nodes[{n}]");
            let a = tuple(p, &w, 2)?;
            Ok([
                number(&a[0], &format!("{w}[0]"))?,
                number(&a[1], &format!("{w}[1]"))?,
            ])
        })
        .collect::<Result<_>>()?;
    if nodes.is_empty() {
        return Err(bad("\"nodes\" is empty"));
    }
    Ok(nodes)
}

/// `fixed`: the clamped nodes, at least one, none twice; returned ascending.
fn read_fixed(v: &Value, n: usize) -> Result<Vec<u32>> {
    let mut fixed = array(key(v, "fixed", "")?, "\"fixed\"")?
        .iter()
        .enumerate()
        .map(|(m, i)| index(i, &format!("fixed[{m}]"), n))
        .collect::<Result<Vec<u32>>>()?;
    if fixed.is_empty() {
        return Err(bad(
            "\"fixed\" is empty: at least one clamped node is needed to hold the network and measure D_far",
        ));
    }
    fixed.sort_unstable();
    if let Some(w) = fixed.windows(2).find(|w| w[0] == w[1]) {
        return Err(bad(format!("\"fixed\" lists node {} twice", w[0])));
    }
    Ok(fixed)
}

/// `bonds`: [i, j, rest, k] between two distinct, separate nodes, no pair twice, rest and k
/// non-negative.
fn read_bonds(v: &Value, nodes: &[[f64; 2]]) -> Result<Vec<Bond>> {
    let n = nodes.len();
    let mut seen = HashSet::new();
    array(key(v, "bonds", "")?, "\"bonds\"")?
        .iter()
        .enumerate()
        .map(|(m, b)| {
            let w = format!("bonds[{m}]");
            let a = tuple(b, &w, 4)?;
            let i = index(&a[0], &format!("{w}[0] (i)"), n)?;
            let j = index(&a[1], &format!("{w}[1] (j)"), n)?;
            let rest = number(&a[2], &format!("{w}[2] (rest)"))?;
            let k = number(&a[3], &format!("{w}[3] (k)"))?;
            if i == j {
                return Err(bad(format!("{w} joins node {i} to itself")));
            }
            if !seen.insert((i.min(j), i.max(j))) {
                return Err(bad(format!(
                    "{w} duplicates an earlier bond between nodes {i} and {j}"
                )));
            }
            let (p, q) = (nodes[i as usize], nodes[j as usize]);
            let len0 = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
            if len0 <= 1e-12 {
                return Err(bad(format!(
                    "{w} has zero initial length: nodes {i} and {j} coincide (length {len0:e})"
                )));
            }
            if rest < 0.0 {
                return Err(bad(format!("{w}[2] (rest) = {rest} must be >= 0")));
            }
            if k < 0.0 {
                return Err(bad(format!("{w}[3] (k) = {k} must be >= 0")));
            }
            Ok(Bond { i, j, rest, k })
        })
        .collect::<Result<Vec<_>>>()
}

/// `triplets`: [j, i, k, c] with three distinct nodes, i the middle one, c non-negative.
fn read_triplets(t: &Value, n: usize) -> Result<Vec<Triplet>> {
    array(t, "\"triplets\"")?
        .iter()
        .enumerate()
        .map(|(m, t)| {
            let w = format!("triplets[{m}]");
            let a = tuple(t, &w, 4)?;
            let j = index(&a[0], &format!("{w}[0] (j)"), n)?;
            let i = index(&a[1], &format!("{w}[1] (i, middle)"), n)?;
            let k = index(&a[2], &format!("{w}[2] (k)"), n)?;
            let c = number(&a[3], &format!("{w}[3] (c)"))?;
            if i == j || i == k || j == k {
                return Err(bad(format!("{w} repeats a node: [{j}, {i}, {k}]")));
            }
            if c < 0.0 {
                return Err(bad(format!("{w}[3] (c) = {c} must be >= 0")));
            }
            Ok(Triplet { j, i, k, c })
        })
        .collect::<Result<Vec<_>>>()
}

/// `dipoles`: {center, outer, bonds} with node and bond indices in range.
fn read_dipoles(d: &Value, n: usize, n_bonds: usize) -> Result<Vec<Dipole>> {
    array(d, "\"dipoles\"")?
        .iter()
        .enumerate()
        .map(|(m, d)| {
            let w = format!("dipoles[{m}]");
            let at = format!(" in {w}");
            let center = index(key(d, "center", &at)?, &format!("{w}.center"), n)?;
            let outer = array(key(d, "outer", &at)?, &format!("{w}.outer"))?
                .iter()
                .enumerate()
                .map(|(q, o)| index(o, &format!("{w}.outer[{q}]"), n))
                .collect::<Result<Vec<_>>>()?;
            let db = array(key(d, "bonds", &at)?, &format!("{w}.bonds"))?
                .iter()
                .enumerate()
                .map(|(q, b)| index(b, &format!("{w}.bonds[{q}] (bond index)"), n_bonds))
                .collect::<Result<Vec<_>>>()?;
            Ok(Dipole {
                center,
                outer,
                bonds: db,
            })
        })
        .collect::<Result<Vec<_>>>()
}

/// `protocol.steps`: an integer in [1, 10000].
fn read_steps(p: &Value) -> Result<u32> {
    let s = key(p, "steps", " in \"protocol\"")?;
    match s.as_u64() {
        Some(s) if (1..=10_000).contains(&s) => Ok(s as u32),
        _ => Err(bad(format!(
            "protocol.steps = {s} must be an integer in [1, 10000]"
        ))),
    }
}

/// `ring`: a list of clamped nodes.
fn read_ring(r: &Value, fixed: &[u32]) -> Result<Vec<u32>> {
    let set: HashSet<u32> = fixed.iter().copied().collect();
    let list = r
        .as_array()
        .ok_or_else(|| bad(format!("ring = {r} must be a list of clamped node indices")))?;
    list.iter()
        .enumerate()
        .map(|(k, x)| match x.as_u64() {
            Some(i) if set.contains(&(i as u32)) => Ok(i as u32),
            _ => Err(bad(format!("ring[{k}] = {x} must be a clamped node index"))),
        })
        .collect::<Result<Vec<u32>>>()
}

/// Writes a network as JSON (the format above). Floats round-trip exactly.
pub fn to_json(net: &Network) -> String {
    let v = json!({
        "nodes": net.nodes,
        "fixed": net.fixed,
        "bonds": net.bonds.iter().map(|b| json!([b.i, b.j, b.rest, b.k])).collect::<Vec<_>>(),
        "triplets": net.triplets.iter().map(|t| json!([t.j, t.i, t.k, t.c])).collect::<Vec<_>>(),
        "dipoles": net.dipoles,
        "protocol": {"steps": net.steps},
        "info": net.info,
        "rules": net.rules,
        "centre": net.centre,
        "ring": net.ring,
    });
    serde_json::to_string(&v).expect("a network always serialises")
}
