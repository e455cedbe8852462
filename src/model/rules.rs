//! Rule sets: how a realization is built, solved and measured.
//!
//! The paper's text (`paper`, the default) and the authors' public code (`authors-code`) build
//! their networks differently; each difference is a named rule that can be switched on alone, so
//! that its effect can be measured on identical realizations (`fibernet reproduce ablation`).
//!
//! | rule | what it does |
//! |---|---|
//! | `second-shell` | for each dipole arm c -> n1 (lattice direction d), the bond n1 -> n1 + d is forced present: every arm starts a straight two-bond fiber c-n1-n2 (not ramped) |
//! | `prune-all` | dangling-bond removal acts on every bond, dipole radial and second-shell bonds included, and counts the clamped nodes too, before the bonds between ring nodes are forced on (those are then drawn like any other bond, from a stream of their own) |
//! | `p1-transverse` | model 1 at p = 1 keeps its six transverse bonds per dipole and ramps them with the radial ones (the authors' p = 1 normaliser: 12 contracting bonds per dipole) |
//! | `outer-patch` | the lattice goes on past the ring to the authors' square patch of L x L nodes (L = 2 ceil(1.28 R2): 64 at R2 = 25), every node beyond the ring clamped; its bonds are drawn (from a stream of their own) and take part in dangling-bond removal, and its hinges free-ring-beyond act on the free nodes |
//! | `ring-dfar` | D_far = sum over the ring nodes of f_i . (x_c - X_i), with x_c the final position of the lattice's centre node, instead of -sum f_i . X_i over the clamped nodes |
//! | `sign-error` | the authors' bending gradient: the two terms from differentiating 1/L1 and 1/L2 in d(|cross|/(L1 L2)) have the wrong sign; equilibrium is a zero of that gradient, and D_far is measured with it (for comparison only: it is not the gradient of any energy) |
//!
//! Rules that cannot change an equilibrium are not built; `docs/rules.md` gives the evidence.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// One switch per rule of the authors' code; all off is the paper's text.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Rules {
    pub second_shell: bool,
    pub prune_all: bool,
    pub p1_transverse: bool,
    pub outer_patch: bool,
    pub ring_dfar: bool,
    pub sign_error: bool,
}

/// The rule names, in canonical order, with a one-line description each.
pub(crate) const RULE_NAMES: [(&str, &str); 6] = [
    (
        "second-shell",
        "force the bond continuing each radial dipole bond outward (c-n1-n2 straight fibers)",
    ),
    (
        "prune-all",
        "dangling-bond removal on every bond and node, dipole arms and ring nodes included",
    ),
    (
        "p1-transverse",
        "model 1 at p = 1 keeps and ramps its transverse bonds (the p = 1 normaliser)",
    ),
    (
        "outer-patch",
        "clamped lattice beyond the ring to the authors' L x L patch (pruning, ring hinges)",
    ),
    (
        "ring-dfar",
        "D_far over the ring only, about the centre node's final position",
    ),
    (
        "sign-error",
        "the authors' bending gradient (sign error in the 1/L terms; comparison only)",
    ),
];

impl Rules {
    /// The paper's text: no rule on.
    pub const PAPER: Rules = Rules {
        second_shell: false,
        prune_all: false,
        p1_transverse: false,
        outer_patch: false,
        ring_dfar: false,
        sign_error: false,
    };

    /// Every rule of the authors' code but the sign error (`authors-code-exact` in the
    /// studies): the authors' networks and measurement with the exact gradient, whose equilibria
    /// always exist.
    pub const AUTHORS_CODE_EXACT: Rules = Rules {
        sign_error: false,
        ..Rules::AUTHORS_CODE
    };

    /// Every rule of the authors' code.
    pub const AUTHORS_CODE: Rules = Rules {
        second_shell: true,
        prune_all: true,
        p1_transverse: true,
        outer_patch: true,
        ring_dfar: true,
        sign_error: true,
    };

    fn flags(&self) -> [bool; 6] {
        [
            self.second_shell,
            self.prune_all,
            self.p1_transverse,
            self.outer_patch,
            self.ring_dfar,
            self.sign_error,
        ]
    }

    fn flag_mut(&mut self, i: usize) -> &mut bool {
        match i {
            0 => &mut self.second_shell,
            1 => &mut self.prune_all,
            2 => &mut self.p1_transverse,
            3 => &mut self.outer_patch,
            4 => &mut self.ring_dfar,
            _ => &mut self.sign_error,
        }
    }

    /// Only the rule called `name` (one of [`RULE_NAMES`]).
    pub fn only(name: &str) -> Option<Rules> {
        let i = RULE_NAMES.iter().position(|(n, _)| *n == name)?;
        let mut r = Rules::PAPER;
        *r.flag_mut(i) = true;
        Some(r)
    }

    pub fn is_paper(&self) -> bool {
        *self == Rules::PAPER
    }

    /// Names of the rules that are on, in canonical order.
    pub fn names(&self) -> Vec<&'static str> {
        self.flags()
            .iter()
            .zip(RULE_NAMES)
            .filter(|(on, _)| **on)
            .map(|(_, (n, _))| n)
            .collect()
    }

    /// Parses `paper`, `authors-code`, or rule names joined by `+` (`second-shell+prune-all`;
    /// `paper+second-shell` and `authors-code` combined with rules are accepted too). The error
    /// names the bad part and lists what is allowed.
    pub fn parse(s: &str) -> Result<Rules, String> {
        let mut r = Rules::PAPER;
        let s = s.trim();
        if s.is_empty() {
            return Err(Self::bad(s, "empty"));
        }
        for part in s.split('+').map(str::trim) {
            match part {
                "paper" => {}
                "authors-code" => r = r.union(Rules::AUTHORS_CODE),
                name => match Rules::only(name) {
                    Some(one) => r = r.union(one),
                    None => return Err(Self::bad(s, &format!("unknown rule {name:?}"))),
                },
            }
        }
        Ok(r)
    }

    fn bad(s: &str, why: &str) -> String {
        let names: Vec<&str> = RULE_NAMES.iter().map(|(n, _)| *n).collect();
        format!(
            "invalid rules {s:?} ({why}): allowed are `paper`, `authors-code`, or rule names \
             joined by `+` from: {}",
            names.join(", ")
        )
    }

    fn union(self, o: Rules) -> Rules {
        let mut r = self;
        for (i, on) in o.flags().iter().enumerate() {
            *r.flag_mut(i) |= on;
        }
        r
    }
}

impl fmt::Display for Rules {
    /// Canonical name: `paper`, `authors-code`, or the rules that are on joined by `+`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_paper() {
            f.write_str("paper")
        } else if *self == Rules::AUTHORS_CODE {
            f.write_str("authors-code")
        } else {
            f.write_str(&self.names().join("+"))
        }
    }
}

impl std::str::FromStr for Rules {
    type Err = String;
    fn from_str(s: &str) -> Result<Rules, String> {
        Rules::parse(s)
    }
}

impl Serialize for Rules {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Rules {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Rules, D::Error> {
        let s = String::deserialize(d)?;
        Rules::parse(&s).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for r in [
            Rules::PAPER,
            Rules::AUTHORS_CODE,
            Rules::only("second-shell").unwrap(),
            Rules::parse("ring-dfar+second-shell").unwrap(),
        ] {
            assert_eq!(Rules::parse(&r.to_string()).unwrap(), r);
        }
        assert_eq!(
            Rules::parse("ring-dfar+second-shell").unwrap().to_string(),
            "second-shell+ring-dfar"
        );
        assert_eq!(
            Rules::parse("second-shell+prune-all+p1-transverse+outer-patch+ring-dfar+sign-error")
                .unwrap(),
            Rules::AUTHORS_CODE
        );
        let e = Rules::parse("second-shel").unwrap_err();
        assert!(e.contains("second-shel") && e.contains("prune-all"), "{e}");
    }
}
