//! The paper's SI Fig. S14 (p_eff against N_d at R2 = 50, the authors' rules and their
//! κ̃ = 1e-6 EMT curve), read off the figure (`data/si/s14-peff-r50.csv`, made by
//! `data/si/digitise_s14.py`), refitted here the way the SI states its line, for the size arm's
//! comparison.

use crate::analysis::stats::{constraints_per_dipole, weighted_linear_fit};

/// The read points: `nd,p_eff,err_up,err_down` after `#` comment lines.
const S14_CSV: &str = include_str!("../../../data/si/s14-peff-r50.csv");

/// R2 of the figure's networks.
pub const S14_R2: f64 = 50.0;

/// The node count the SI's constraint counting uses at R2 = 50 (its "∼17" is 3 N × slope).
pub const S14_NODES: usize = 9271;

/// The slope and its standard error as the SI states them.
pub const S14_STATED: (f64, f64) = (5.99e-4, 0.27e-4);

/// How precisely a marker centre is read: half a pixel of the figure's raster, in p_eff.
pub const S14_READING: f64 = 2.3e-4;

/// The line refitted through the read points.
#[derive(Clone, Copy, Debug)]
pub struct S14Fit {
    pub points: usize,
    /// Unweighted least squares (the SI's line: its slope and intercept are reproduced).
    pub slope: f64,
    /// The unweighted fit's standard error from its residuals.
    pub slope_se: f64,
    pub intercept: f64,
    /// The slope's error from the reading alone ([`S14_READING`] per point, independent).
    pub reading_se: f64,
    /// Weighted by the error bars (half their length as sigma), for contrast.
    pub weighted_slope: f64,
}

impl S14Fit {
    /// n_c^d = 3 N × slope at the SI's N, with the standard error of `se`.
    pub fn n_c(&self, se: f64) -> (f64, f64) {
        constraints_per_dipole(self.slope, se, S14_NODES)
    }
}

/// The read points (N_d, p_eff, err_up, err_down).
pub fn s14_points() -> Vec<(f64, f64, f64, f64)> {
    S14_CSV
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("nd,") && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| {
                    x.trim()
                        .parse()
                        .expect("data/si/s14-peff-r50.csv: a number")
                })
                .collect();
            (v[0], v[1], v[2], v[3])
        })
        .collect()
}

/// The refit of [`s14_points`].
pub fn s14_fit() -> S14Fit {
    let pts = s14_points();
    let x: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let y: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let plain = weighted_linear_fit(&x, &y, &vec![S14_READING; x.len()])
        .expect("data/si/s14-peff-r50.csv: a line through its points");
    let bars: Vec<f64> = pts.iter().map(|p| 0.5 * (p.2 + p.3)).collect();
    let weighted = weighted_linear_fit(&x, &y, &bars).expect("data/si/s14-peff-r50.csv: bars");
    S14Fit {
        points: pts.len(),
        slope: plain.slope,
        slope_se: plain.slope_se_scaled.unwrap_or(f64::NAN),
        intercept: plain.intercept,
        reading_se: plain.slope_se,
        weighted_slope: weighted.slope,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_read_points_give_back_the_sis_line() {
        let f = s14_fit();
        assert_eq!(f.points, 11);
        // The SI's line is 5.99e-4 N_d + 0.51: the reading reproduces it.
        assert!((f.slope / S14_STATED.0 - 1.0).abs() < 0.01, "{f:?}");
        assert!((f.intercept - 0.51).abs() < 0.005, "{f:?}");
        // The reading error is a small part of the fit's own.
        assert!(f.reading_se < 0.2 * f.slope_se, "{f:?}");
        // Its "∼17 constraints per dipole".
        let (n, _) = f.n_c(f.slope_se);
        assert!((16.0..18.0).contains(&n), "{n}");
    }
}
