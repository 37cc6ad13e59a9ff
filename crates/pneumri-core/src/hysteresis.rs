//! Prandtl–Ishlinskii (PI) hysteresis: play operators, their weighted
//! superposition, its exact inverse, and the modified PI model for asymmetric
//! loops (dead-zone operators after the PI output).
//!
//! # Model
//!
//! A discrete play (backlash) operator of threshold `r >= 0` maps the input
//! sequence `x_k` to
//!
//! ```text
//! z_k = max(x_k - r, min(x_k + r, z_{k-1}))
//! ```
//!
//! where `z_{-1}` is its initial state.  The PI model is
//! `y_k = offset + sum_i w_i z_{i,k}` with thresholds `0 = r_0 < r_1 < ... < r_{n-1}`.
//! Since `r_0 = 0`, operator 0 is the identity and `w_0` is the slope of the
//! model right after an input reversal.
//!
//! # Invertibility
//!
//! On any monotone input branch the model is piecewise linear with slopes
//! `W_k = w_0 + ... + w_k` (one more operator joins the motion each time the
//! travel since the last reversal passes a threshold).  The model is therefore
//! strictly increasing, and invertible, exactly when every partial sum `W_k` is
//! positive (`w_0 > 0` is the first of these conditions).  The inverse is again a
//! PI model (Krejčí, Kuhnen):
//!
//! ```text
//! r'_i = sum_{j<=i} w_j (r_i - r_j)          (the output travel at which operator i joins)
//! w'_0 = 1 / w_0
//! w'_i = -w_i / (W_i W_{i-1})                (= 1/W_i - 1/W_{i-1})
//! offset' = -offset / W_{n-1}
//! ```
//!
//! # States
//!
//! The state is the vector `z_i` of the operator outputs at the previous sample
//! (`z_0` is the previous input).  A state is *admissible* when
//! `|z_i - z_{i-1}| <= r_i - r_{i-1}`; every state an input history can produce
//! is admissible, and only then is the model monotone on the first sample.
//! The inverse built by [`PlayHysteresis::inverse`] starts from the state
//!
//! ```text
//! z'_k = y_prev + sum_{j<=k} w_j (z_k - z_j),     y_prev = offset + sum_i w_i z_i,
//! ```
//!
//! which puts its activation points (`z'_k +- r'_k`) at the model output of the
//! forward activation points (`z_k +- r_k`).  With it, `inverse(model(x)) = x`
//! holds from the very first sample, and the relation is preserved by every
//! step of both models.
//!
//! # Modified PI
//!
//! For loops that are not point-symmetric, the PI output `u` goes through a
//! memoryless superposition of dead-zone operators `y = sum_j g_j s_{d_j}(u)` with
//! `s_d(u) = max(u - d, 0)` for `d > 0`, `min(u - d, 0)` for `d < 0` and `u` for
//! `d = 0`.  Its inverse is a dead-zone superposition of the same kind, and the
//! inverse of the modified model applies the inverse dead zones first and the
//! inverse PI second.

use crate::error::{Error, Result};

/// Relative tolerance used when checking that a given state is admissible.
const STATE_TOL: f64 = 1e-9;

/// One step of a play operator of threshold `r` with previous output `z`.
#[inline(always)]
pub fn play(x: f64, r: f64, z: f64) -> f64 {
    (x - r).max((x + r).min(z))
}

fn fmt_list(v: &[f64]) -> String {
    const SHOW: usize = 8;
    let mut s = String::from("[");
    for (i, x) in v.iter().take(SHOW).enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&x.to_string());
    }
    if v.len() > SHOW {
        s.push_str(&format!(", ... ({} values)", v.len()));
    }
    s.push(']');
    s
}

/// Checks play thresholds: non-empty, finite, `>= 0`, strictly increasing and,
/// when `zero_first`, starting with exactly 0.
fn check_thresholds(field: &str, r: &[f64], zero_first: bool) -> Result<()> {
    if r.is_empty() {
        return Err(Error::input(field, "[]", "at least one threshold"));
    }
    for (i, &ri) in r.iter().enumerate() {
        if !ri.is_finite() || ri < 0.0 {
            return Err(Error::input(format!("{field}[{i}]"), ri, "a finite number >= 0"));
        }
        if i > 0 && ri <= r[i - 1] {
            return Err(Error::input(
                format!("{field}[{i}]"),
                ri,
                format!("thresholds strictly increasing: a number > {field}[{}] = {}", i - 1, r[i - 1]),
            ));
        }
    }
    if zero_first && r[0] != 0.0 {
        return Err(Error::input(
            format!("{field}[0]"),
            r[0],
            "0 (the first operator is the identity; a model without it is not invertible)",
        ));
    }
    Ok(())
}

/// Checks weights for invertibility: finite, `w_0 > 0`, all partial sums `> 0`.
fn check_weights(field: &str, w: &[f64], n: usize, threshold_field: &str) -> Result<()> {
    if w.len() != n {
        return Err(Error::input(
            field,
            format!("{} values", w.len()),
            format!("as many weights as {threshold_field} ({n})"),
        ));
    }
    let mut sum = 0.0;
    for (i, &wi) in w.iter().enumerate() {
        if !wi.is_finite() {
            return Err(Error::input(format!("{field}[{i}]"), wi, "a finite number"));
        }
        sum += wi;
        if i == 0 && wi <= 0.0 {
            return Err(Error::input(
                format!("{field}[0]"),
                wi,
                "a finite number > 0 (the model must be invertible)",
            ));
        }
        if sum <= 0.0 {
            return Err(Error::input(
                format!("{field}[{i}]"),
                wi,
                format!(
                    "a value keeping the partial sum {field}[0] + ... + {field}[{i}] > 0 \
                     (it is {sum}; the model must be invertible)"
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that a state is finite, of the right length and admissible.
fn check_state(field: &str, r: &[f64], z: &[f64]) -> Result<()> {
    if z.len() != r.len() {
        return Err(Error::input(
            field,
            format!("{} values", z.len()),
            format!("one value per operator ({})", r.len()),
        ));
    }
    for (i, &zi) in z.iter().enumerate() {
        if !zi.is_finite() {
            return Err(Error::input(format!("{field}[{i}]"), zi, "a finite number"));
        }
        if i > 0 {
            let d = (zi - z[i - 1]).abs();
            let allowed = r[i] - r[i - 1];
            let tol = STATE_TOL * (1.0 + zi.abs() + z[i - 1].abs() + r[i]);
            if d > allowed + tol {
                return Err(Error::input(
                    format!("{field}[{i}]"),
                    zi,
                    format!(
                        "an admissible state: |{field}[{i}] - {field}[{}]| <= thresholds[{i}] - thresholds[{}] = {allowed} \
                         (got a difference of {d})",
                        i - 1,
                        i - 1
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Checks that every input sample is finite.
fn check_input(x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(k) => Err(Error::input(format!("x[{k}]"), x[k], "a finite number")),
        None => Ok(()),
    }
}

fn check_out_len(x: &[f64], out: &[f64]) -> Result<()> {
    if x.len() != out.len() {
        return Err(Error::input(
            "out",
            format!("{} values", out.len()),
            format!("as many values as the input ({})", x.len()),
        ));
    }
    Ok(())
}

/// The outputs of a bank of play operators (no weights), row-major
/// `out[k * n + i] = z_i` at sample `k`, with `n = thresholds.len()`.
///
/// Thresholds must be finite, `>= 0` and strictly increasing (any first value);
/// `initial_state` is the operator outputs before the first sample (zeros if
/// `None`).  This is the regressor matrix of PI identification.
pub fn play_outputs(thresholds: &[f64], initial_state: Option<&[f64]>, x: &[f64], out: &mut [f64]) -> Result<()> {
    check_thresholds("thresholds", thresholds, false)?;
    let n = thresholds.len();
    let mut z = match initial_state {
        Some(s) => {
            check_state("initial_state", thresholds, s)?;
            s.to_vec()
        }
        None => vec![0.0; n],
    };
    check_input(x)?;
    if out.len() != x.len() * n {
        return Err(Error::input(
            "out",
            format!("{} values", out.len()),
            format!("samples x operators = {} values", x.len() * n),
        ));
    }
    for (&xk, row) in x.iter().zip(out.chunks_exact_mut(n)) {
        for ((zi, &ri), o) in z.iter_mut().zip(thresholds).zip(row.iter_mut()) {
            *zi = play(xk, ri, *zi);
            *o = *zi;
        }
    }
    Ok(())
}

/// Thresholds and weights of the inverse PI model (see the module docs).
/// The parameters must already be valid (sorted, invertible).
fn inverse_parameters(r: &[f64], w: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = r.len();
    let mut ri = Vec::with_capacity(n);
    let mut wi = Vec::with_capacity(n);
    // r'_i = sum_{j<=i} w_j (r_i - r_j) = W_i r_i - sum_{j<=i} w_j r_j, computed
    // incrementally as r'_i = r'_{i-1} + W_{i-1} (r_i - r_{i-1}) to keep it monotone.
    let mut big_w = 0.0; // W_{i-1}
    let mut rp = 0.0;
    for i in 0..n {
        if i > 0 {
            rp += big_w * (r[i] - r[i - 1]);
        }
        let big_w_prev = big_w;
        big_w += w[i];
        ri.push(rp);
        wi.push(if i == 0 { 1.0 / w[0] } else { -w[i] / (big_w * big_w_prev) });
    }
    (ri, wi)
}

/// A Prandtl–Ishlinskii model with its state: `y = offset + sum_i w_i play_{r_i}(x)`.
///
/// ```
/// # use pneumri_core::hysteresis::PlayHysteresis;
/// let mut pi = PlayHysteresis::new(vec![0.0, 0.5, 1.0], vec![1.0, 0.5, 0.25]).unwrap();
/// let inv = pi.inverse();
/// let x = [0.0, 1.0, 2.0, 0.5, -1.0, 1.5];
/// let mut y = [0.0; 6];
/// pi.apply_slice(&x, &mut y).unwrap();
/// let mut inv = inv;
/// let mut back = [0.0; 6];
/// inv.apply_slice(&y, &mut back).unwrap();
/// for (a, b) in x.iter().zip(&back) { assert!((a - b).abs() < 1e-12); }
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PlayHysteresis {
    thresholds: Vec<f64>,
    weights: Vec<f64>,
    offset: f64,
    state: Vec<f64>,
}

impl PlayHysteresis {
    /// A model with zero initial state and no offset.
    ///
    /// Thresholds: finite, strictly increasing, the first exactly 0.  Weights:
    /// one per threshold, finite, `w_0 > 0` and every partial sum `> 0`.
    pub fn new(thresholds: Vec<f64>, weights: Vec<f64>) -> Result<Self> {
        check_thresholds("thresholds", &thresholds, true)?;
        check_weights("weights", &weights, thresholds.len(), "thresholds")?;
        let n = thresholds.len();
        Ok(Self { thresholds, weights, offset: 0.0, state: vec![0.0; n] })
    }

    /// The same model with an output offset (`y = offset + sum ...`).
    pub fn with_offset(mut self, offset: f64) -> Result<Self> {
        if !offset.is_finite() {
            return Err(Error::input("offset", offset, "a finite number"));
        }
        self.offset = offset;
        Ok(self)
    }

    /// The same model with the given state (see [`PlayHysteresis::set_state`]).
    pub fn with_state(mut self, state: &[f64]) -> Result<Self> {
        self.set_state(state)?;
        Ok(self)
    }

    /// Sets the operator outputs "before the next sample".  The state must be
    /// finite, one value per operator and admissible:
    /// `|z_i - z_{i-1}| <= r_i - r_{i-1}`.
    pub fn set_state(&mut self, state: &[f64]) -> Result<()> {
        check_state("initial_state", &self.thresholds, state)?;
        self.state.copy_from_slice(state);
        Ok(())
    }

    /// Puts every operator at rest at input `x` (all outputs equal to `x`).
    pub fn relax(&mut self, x: f64) -> Result<()> {
        if !x.is_finite() {
            return Err(Error::input("x", x, "a finite number"));
        }
        self.state.iter_mut().for_each(|z| *z = x);
        Ok(())
    }

    /// The thresholds `r_i`.
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }

    /// The weights `w_i`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The output offset.
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// The current operator outputs.
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// The number of operators.
    pub fn len(&self) -> usize {
        self.thresholds.len()
    }

    /// Always false (a model has at least one operator).
    pub fn is_empty(&self) -> bool {
        self.thresholds.is_empty()
    }

    /// The model output that corresponds to the current state.
    pub fn output(&self) -> f64 {
        self.offset + self.weights.iter().zip(&self.state).map(|(w, z)| w * z).sum::<f64>()
    }

    /// One sample: updates the state and returns the output.
    pub fn step(&mut self, x: f64) -> Result<f64> {
        if !x.is_finite() {
            return Err(Error::input("x", x, "a finite number"));
        }
        Ok(self.step_unchecked(x))
    }

    #[inline(always)]
    fn step_unchecked(&mut self, x: f64) -> f64 {
        // Two passes (state update, then a dot product with four partial sums)
        // so that both vectorise; the inputs are finite, so comparisons equal
        // the max/min of `play`.
        for (z, &r) in self.state.iter_mut().zip(&self.thresholds) {
            let lo = x - r;
            let hi = x + r;
            let v = if *z > hi { hi } else { *z };
            *z = if v < lo { lo } else { v };
        }
        let mut acc = [0.0f64; 4];
        let zs = self.state.chunks_exact(4);
        let ws = self.weights.chunks_exact(4);
        let (zr, wr) = (zs.remainder(), ws.remainder());
        for (z4, w4) in zs.zip(ws) {
            for j in 0..4 {
                acc[j] += w4[j] * z4[j];
            }
        }
        let mut y = (acc[0] + acc[1]) + (acc[2] + acc[3]);
        for (z, w) in zr.iter().zip(wr) {
            y += w * z;
        }
        self.offset + y
    }

    /// Runs the model over `x`, writing `out` (same length), continuing from
    /// and updating the state.  A non-finite sample is an error and leaves
    /// the state untouched.
    pub fn apply_slice(&mut self, x: &[f64], out: &mut [f64]) -> Result<()> {
        check_out_len(x, out)?;
        check_input(x)?;
        for (&xk, o) in x.iter().zip(out.iter_mut()) {
            *o = self.step_unchecked(xk);
        }
        Ok(())
    }

    /// The exact inverse model, starting from the state consistent with this
    /// model's current state: feeding it this model's output (from now on)
    /// gives back this model's input.
    pub fn inverse(&self) -> Self {
        let (thresholds, weights) = inverse_parameters(&self.thresholds, &self.weights);
        let total: f64 = self.weights.iter().sum();
        let y_prev = self.output();
        // z'_k = y_prev + W_k z_k - S_k, with S_k = sum_{j<=k} w_j z_j.
        let mut state = Vec::with_capacity(self.len());
        let (mut big_w, mut s) = (0.0, 0.0);
        for (&w, &z) in self.weights.iter().zip(&self.state) {
            big_w += w;
            s += w * z;
            state.push(y_prev + (big_w * z - s));
        }
        Self { thresholds, weights, offset: -self.offset / total, state }
    }
}

/// A memoryless weighted superposition of dead-zone operators,
/// `y = sum_j g_j s_{d_j}(u)`, used after the PI output for asymmetric loops.
#[derive(Debug, Clone, PartialEq)]
pub struct DeadZones {
    thresholds: Vec<f64>,
    weights: Vec<f64>,
    /// index of the threshold 0
    zero: usize,
}

impl DeadZones {
    /// Thresholds: finite, strictly increasing, one of them exactly 0.  Weights:
    /// one per threshold, finite, the weight at 0 `> 0`, and the partial sums
    /// from 0 outwards (towards positive and towards negative thresholds) `> 0`,
    /// so that the map is strictly increasing.
    pub fn new(thresholds: Vec<f64>, weights: Vec<f64>) -> Result<Self> {
        let f = "deadzone_thresholds";
        let g = "deadzone_weights";
        if thresholds.is_empty() {
            return Err(Error::input(f, "[]", "at least the threshold 0"));
        }
        for (i, &d) in thresholds.iter().enumerate() {
            if !d.is_finite() {
                return Err(Error::input(format!("{f}[{i}]"), d, "a finite number"));
            }
            if i > 0 && d <= thresholds[i - 1] {
                return Err(Error::input(
                    format!("{f}[{i}]"),
                    d,
                    format!("thresholds strictly increasing: a number > {}", thresholds[i - 1]),
                ));
            }
        }
        let zero = thresholds.iter().position(|&d| d == 0.0).ok_or_else(|| {
            Error::input(f, fmt_list(&thresholds), "a list that contains 0 (the identity dead zone)")
        })?;
        if weights.len() != thresholds.len() {
            return Err(Error::input(
                g,
                format!("{} values", weights.len()),
                format!("as many weights as {f} ({})", thresholds.len()),
            ));
        }
        if let Some(i) = weights.iter().position(|w| !w.is_finite()) {
            return Err(Error::input(format!("{g}[{i}]"), weights[i], "a finite number"));
        }
        if weights[zero] <= 0.0 {
            return Err(Error::input(
                format!("{g}[{zero}]"),
                weights[zero],
                "a number > 0 (the weight of the dead zone at 0; the model must be invertible)",
            ));
        }
        let check_side = |idx: &mut dyn Iterator<Item = usize>| -> Result<()> {
            let mut sum = weights[zero];
            for i in idx {
                sum += weights[i];
                if sum <= 0.0 {
                    return Err(Error::input(
                        format!("{g}[{i}]"),
                        weights[i],
                        format!(
                            "a value keeping the partial sum from the zero dead zone to this one > 0 \
                             (it is {sum}; the model must be invertible)"
                        ),
                    ));
                }
            }
            Ok(())
        };
        check_side(&mut (zero + 1..thresholds.len()))?;
        check_side(&mut (0..zero).rev())?;
        Ok(Self { thresholds, weights, zero })
    }

    /// The identity (one dead zone at 0 with weight 1).
    pub fn identity() -> Self {
        Self { thresholds: vec![0.0], weights: vec![1.0], zero: 0 }
    }

    /// The thresholds `d_j`.
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }

    /// The weights `g_j`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// `sum_j g_j s_{d_j}(u)`.
    #[inline]
    pub fn eval(&self, u: f64) -> f64 {
        let mut y = 0.0;
        for (&d, &g) in self.thresholds.iter().zip(&self.weights) {
            let s = if d > 0.0 {
                (u - d).max(0.0)
            } else if d < 0.0 {
                (u - d).min(0.0)
            } else {
                u
            };
            y += g * s;
        }
        y
    }

    /// The inverse dead-zone superposition: thresholds `d'_j = S(d_j)`, weight
    /// `1/g_0` at 0 and `1/G_j - 1/G_{j-1}` outwards, with `G_j` the partial
    /// sums from 0 outwards.
    pub fn inverse(&self) -> Self {
        let n = self.thresholds.len();
        let mut thresholds = vec![0.0; n];
        let mut weights = vec![0.0; n];
        weights[self.zero] = 1.0 / self.weights[self.zero];
        for side in [true, false] {
            let idx: Vec<usize> =
                if side { (self.zero + 1..n).collect() } else { (0..self.zero).rev().collect() };
            let mut g_prev = self.weights[self.zero];
            let mut d_prev = 0.0;
            let mut s = 0.0;
            for i in idx {
                // S is linear with slope g_prev between the previous threshold and this one.
                s += g_prev * (self.thresholds[i] - d_prev);
                d_prev = self.thresholds[i];
                thresholds[i] = s;
                let g = g_prev + self.weights[i];
                weights[i] = 1.0 / g - 1.0 / g_prev;
                g_prev = g;
            }
        }
        Self { thresholds, weights, zero: self.zero }
    }
}

/// The modified PI model for asymmetric loops: `y = D[PI[x]]` with `D` a
/// [`DeadZones`] superposition, or, for an inverse, `x = PI'[D'[y]]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModifiedPlayHysteresis {
    pi: PlayHysteresis,
    deadzones: DeadZones,
    /// false: dead zones after the PI (a forward model); true: before (an inverse)
    deadzones_first: bool,
}

impl ModifiedPlayHysteresis {
    /// `y = D[PI[x]]`.
    pub fn new(pi: PlayHysteresis, deadzones: DeadZones) -> Self {
        Self { pi, deadzones, deadzones_first: false }
    }

    /// The PI part (with its state).
    pub fn pi(&self) -> &PlayHysteresis {
        &self.pi
    }

    /// Mutable access to the PI part, e.g. to set its state.
    pub fn pi_mut(&mut self) -> &mut PlayHysteresis {
        &mut self.pi
    }

    /// The dead-zone part.
    pub fn deadzones(&self) -> &DeadZones {
        &self.deadzones
    }

    /// True for an inverse model (dead zones applied first).
    pub fn deadzones_first(&self) -> bool {
        self.deadzones_first
    }

    /// One sample.
    pub fn step(&mut self, x: f64) -> Result<f64> {
        if !x.is_finite() {
            return Err(Error::input("x", x, "a finite number"));
        }
        Ok(self.step_unchecked(x))
    }

    #[inline(always)]
    fn step_unchecked(&mut self, x: f64) -> f64 {
        if self.deadzones_first {
            let u = self.deadzones.eval(x);
            self.pi.step_unchecked(u)
        } else {
            let u = self.pi.step_unchecked(x);
            self.deadzones.eval(u)
        }
    }

    /// Runs the model over `x` into `out`, continuing from the state.
    pub fn apply_slice(&mut self, x: &[f64], out: &mut [f64]) -> Result<()> {
        check_out_len(x, out)?;
        check_input(x)?;
        for (&xk, o) in x.iter().zip(out.iter_mut()) {
            *o = self.step_unchecked(xk);
        }
        Ok(())
    }

    /// The exact inverse, with the state consistent with the current one.
    pub fn inverse(&self) -> Self {
        Self { pi: self.pi.inverse(), deadzones: self.deadzones.inverse(), deadzones_first: !self.deadzones_first }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (xorshift), to keep the tests std-only.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.next()
        }
    }

    fn random_model(rng: &mut Rng) -> PlayHysteresis {
        let n = 1 + (rng.next() * 12.0) as usize;
        let mut r = vec![0.0];
        for _ in 1..n {
            let last = *r.last().unwrap();
            r.push(last + rng.range(0.01, 0.5));
        }
        // weights with negative entries but positive partial sums
        let mut w = vec![rng.range(0.2, 2.0)];
        let mut sum = w[0];
        for _ in 1..n {
            let wi = rng.range(-0.9 * sum, 1.0);
            sum += wi;
            w.push(wi);
        }
        PlayHysteresis::new(r, w).unwrap().with_offset(rng.range(-1.0, 1.0)).unwrap()
    }

    /// An admissible random state near `x0`.
    fn random_state(rng: &mut Rng, r: &[f64], x0: f64) -> Vec<f64> {
        let mut z = vec![x0];
        for i in 1..r.len() {
            let d = r[i] - r[i - 1];
            z.push(z[i - 1] + rng.range(-d, d));
        }
        z
    }

    fn random_input(rng: &mut Rng, n: usize) -> Vec<f64> {
        let mut x = vec![rng.range(-2.0, 2.0)];
        for _ in 1..n {
            let last = *x.last().unwrap();
            x.push(last + rng.range(-0.6, 0.6));
        }
        x
    }

    #[test]
    fn zero_threshold_play_is_identity() {
        let mut rng = Rng(7);
        let mut z = 3.0;
        for _ in 0..100 {
            let x = rng.range(-5.0, 5.0);
            z = play(x, 0.0, z);
            assert_eq!(z, x);
        }
        let mut pi = PlayHysteresis::new(vec![0.0], vec![2.0]).unwrap();
        let x = random_input(&mut rng, 50);
        let mut y = vec![0.0; 50];
        pi.apply_slice(&x, &mut y).unwrap();
        for (a, b) in x.iter().zip(&y) {
            assert_eq!(2.0 * a, *b);
        }
    }

    #[test]
    fn play_operator_matches_backlash_definition() {
        let x = [0.0, 1.0, 2.0, 1.5, 0.5, 1.0, -1.0];
        let mut z = 0.0;
        let expected = [0.0, 0.5, 1.5, 1.5, 1.0, 1.0, -0.5];
        for (xk, e) in x.iter().zip(expected) {
            z = play(*xk, 0.5, z);
            assert!((z - e).abs() < 1e-15, "{z} vs {e}");
        }
    }

    #[test]
    fn periodic_input_settles_to_closed_loop_after_first_cycle() {
        let pi = PlayHysteresis::new(vec![0.0, 0.3, 0.7, 1.2], vec![1.0, 0.4, -0.2, 0.3]).unwrap();
        let period = 200;
        let x: Vec<f64> = (0..4 * period)
            .map(|k| 2.0 * (2.0 * std::f64::consts::PI * k as f64 / period as f64).sin())
            .collect();
        let mut y = vec![0.0; x.len()];
        pi.clone().apply_slice(&x, &mut y).unwrap();
        for k in period..3 * period {
            assert!((y[k] - y[k + period]).abs() < 1e-12);
        }
        // the first quarter (initial loading from the zero state) differs from the loop
        let differs = (0..period).any(|k| (y[k] - y[k + period]).abs() > 1e-6);
        assert!(differs);
    }

    #[test]
    fn inverse_parameters_match_published_formula() {
        let r = [0.0, 0.2, 0.5, 1.0];
        let w = [1.0, 0.5, -0.3, 0.4];
        let inv = PlayHysteresis::new(r.to_vec(), w.to_vec()).unwrap().inverse();
        for i in 0..4 {
            let ri: f64 = (0..=i).map(|j| w[j] * (r[i] - r[j])).sum();
            assert!((inv.thresholds()[i] - ri).abs() < 1e-14);
            let wi = if i == 0 {
                1.0 / w[0]
            } else {
                let a: f64 = w[..=i].iter().sum();
                let b: f64 = w[..i].iter().sum();
                -w[i] / (a * b)
            };
            assert!((inv.weights()[i] - wi).abs() < 1e-14);
        }
    }

    #[test]
    fn inverse_undoes_model_for_random_parameters_and_states() {
        let mut rng = Rng(0x9e3779b97f4a7c15);
        for case in 0..200 {
            let mut pi = random_model(&mut rng);
            let x = random_input(&mut rng, 300);
            if case % 2 == 1 {
                let x0 = rng.range(-2.0, 2.0);
                let z = random_state(&mut rng, pi.thresholds(), x0);
                pi.set_state(&z).unwrap();
            }
            let mut inv = pi.inverse();
            let mut y = vec![0.0; x.len()];
            pi.apply_slice(&x, &mut y).unwrap();
            let mut back = vec![0.0; x.len()];
            inv.apply_slice(&y, &mut back).unwrap();
            for k in 0..x.len() {
                assert!((x[k] - back[k]).abs() < 1e-9 * (1.0 + x[k].abs()), "case {case} k {k}: {} vs {}", x[k], back[k]);
            }
            // and the other way round: model(inverse(y)) = y
            let mut pi2 = pi.clone();
            let mut inv2 = pi2.inverse();
            let mut xi = vec![0.0; y.len()];
            inv2.apply_slice(&y, &mut xi).unwrap();
            let mut yy = vec![0.0; y.len()];
            pi2.apply_slice(&xi, &mut yy).unwrap();
            for k in 0..y.len() {
                assert!((y[k] - yy[k]).abs() < 1e-9 * (1.0 + y[k].abs()));
            }
        }
    }

    #[test]
    fn inverse_of_inverse_is_the_model() {
        let mut rng = Rng(99);
        let mut pi = random_model(&mut rng);
        let z = random_state(&mut rng, pi.thresholds(), 0.3);
        pi.set_state(&z).unwrap();
        let back = pi.inverse().inverse();
        for (a, b) in pi.thresholds().iter().zip(back.thresholds()) {
            assert!((a - b).abs() < 1e-12);
        }
        for (a, b) in pi.weights().iter().zip(back.weights()) {
            assert!((a - b).abs() < 1e-12);
        }
        for (a, b) in pi.state().iter().zip(back.state()) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!((pi.offset() - back.offset()).abs() < 1e-12);
    }

    #[test]
    fn relaxed_state_maps_to_relaxed_inverse() {
        let mut pi = PlayHysteresis::new(vec![0.0, 0.5, 1.0], vec![1.0, 0.5, 0.5]).unwrap().with_offset(0.2).unwrap();
        pi.relax(1.5).unwrap();
        let inv = pi.inverse();
        let y0 = pi.output();
        for z in inv.state() {
            assert!((z - y0).abs() < 1e-14);
        }
    }

    #[test]
    fn invalid_parameters_are_rejected_with_the_field_named() {
        let err = |r: Vec<f64>, w: Vec<f64>| match PlayHysteresis::new(r, w) {
            Err(Error::Input { field, .. }) => field,
            other => panic!("expected an input error, got {other:?}"),
        };
        assert_eq!(err(vec![], vec![]), "thresholds");
        assert_eq!(err(vec![0.0, 0.5, 0.4], vec![1.0; 3]), "thresholds[2]");
        assert_eq!(err(vec![0.0, -0.5], vec![1.0; 2]), "thresholds[1]");
        assert_eq!(err(vec![0.1, 0.5], vec![1.0; 2]), "thresholds[0]");
        assert_eq!(err(vec![0.0, f64::NAN], vec![1.0; 2]), "thresholds[1]");
        assert_eq!(err(vec![0.0, 0.5], vec![1.0]), "weights");
        assert_eq!(err(vec![0.0, 0.5], vec![0.0, 1.0]), "weights[0]");
        assert_eq!(err(vec![0.0, 0.5, 1.0], vec![1.0, -0.5, -0.5]), "weights[2]");
        assert_eq!(err(vec![0.0, 0.5], vec![1.0, f64::INFINITY]), "weights[1]");
        let msg = PlayHysteresis::new(vec![0.0, 0.5], vec![-1.0, 2.0]).unwrap_err().to_string();
        assert!(msg.starts_with("weights[0]: got -1; allowed:"), "{msg}");

        let mut pi = PlayHysteresis::new(vec![0.0, 0.5], vec![1.0, 1.0]).unwrap();
        assert!(matches!(pi.set_state(&[0.0, 0.6]), Err(Error::Input { ref field, .. }) if field == "initial_state[1]"));
        assert!(matches!(pi.set_state(&[0.0]), Err(Error::Input { ref field, .. }) if field == "initial_state"));
        assert!(pi.set_state(&[0.0, 0.5]).is_ok());
        let mut out = [0.0; 3];
        let before = pi.state().to_vec();
        assert!(matches!(pi.apply_slice(&[0.0, f64::NAN, 1.0], &mut out), Err(Error::Input { ref field, .. }) if field == "x[1]"));
        assert_eq!(pi.state(), &before[..]);
        assert!(matches!(pi.apply_slice(&[0.0, 1.0], &mut out), Err(Error::Input { ref field, .. }) if field == "out"));
        assert!(pi.clone().with_offset(f64::NAN).is_err());
    }

    #[test]
    fn play_outputs_are_the_operator_columns() {
        let r = [0.0, 0.4, 0.9];
        let w = [0.7, 0.2, 0.1];
        let mut rng = Rng(5);
        let x = random_input(&mut rng, 100);
        let mut z = vec![0.0; 300];
        play_outputs(&r, None, &x, &mut z).unwrap();
        let mut pi = PlayHysteresis::new(r.to_vec(), w.to_vec()).unwrap();
        let mut y = vec![0.0; 100];
        pi.apply_slice(&x, &mut y).unwrap();
        for k in 0..100 {
            let yk: f64 = (0..3).map(|i| w[i] * z[3 * k + i]).sum();
            assert!((yk - y[k]).abs() < 1e-12);
        }
        assert!(play_outputs(&[0.5, 0.1], None, &x, &mut z).is_err());
    }

    #[test]
    fn deadzone_inverse_and_validation() {
        let dz = DeadZones::new(vec![-1.0, -0.3, 0.0, 0.5, 1.5], vec![0.4, -0.2, 1.0, 0.6, -0.5]).unwrap();
        let inv = dz.inverse();
        for k in -300..300 {
            let u = k as f64 * 0.01;
            assert!((inv.eval(dz.eval(u)) - u).abs() < 1e-12);
        }
        let field = |r: Vec<f64>, w: Vec<f64>| match DeadZones::new(r, w) {
            Err(Error::Input { field, .. }) => field,
            other => panic!("expected an error, got {other:?}"),
        };
        assert_eq!(field(vec![0.1, 0.5], vec![1.0, 1.0]), "deadzone_thresholds");
        assert_eq!(field(vec![0.0, -0.5], vec![1.0, 1.0]), "deadzone_thresholds[1]");
        assert_eq!(field(vec![-0.5, 0.0], vec![1.0, 0.0]), "deadzone_weights[1]");
        assert_eq!(field(vec![-0.5, 0.0, 1.0], vec![-1.5, 1.0, 0.0]), "deadzone_weights[0]");
        assert_eq!(field(vec![0.0, 1.0], vec![1.0]), "deadzone_weights");
    }

    #[test]
    fn modified_pi_inverse_undoes_model() {
        let mut rng = Rng(1234);
        for _ in 0..50 {
            let mut pi = random_model(&mut rng);
            let x0 = rng.range(-1.0, 1.0);
            let z = random_state(&mut rng, pi.thresholds(), x0);
            pi.set_state(&z).unwrap();
            let dz = DeadZones::new(vec![-0.8, 0.0, 0.4, 1.1], vec![0.3, 1.0, 0.5, -0.4]).unwrap();
            let mut m = ModifiedPlayHysteresis::new(pi, dz);
            let mut inv = m.inverse();
            assert!(inv.deadzones_first());
            let x = random_input(&mut rng, 200);
            let mut y = vec![0.0; 200];
            m.apply_slice(&x, &mut y).unwrap();
            let mut back = vec![0.0; 200];
            inv.apply_slice(&y, &mut back).unwrap();
            for k in 0..200 {
                assert!((x[k] - back[k]).abs() < 1e-9 * (1.0 + x[k].abs()));
            }
        }
    }
}
