//! Nonparametric FRFs of both paths from a record: two-input H1 (or instrumental variables in
//! closed loop), coherence and variance per bin.
//!
//! # Design
//! The payload acceleration is `Y = G_v V + G_b B + N` with two inputs, the coil voltage `V`
//! and the base acceleration `B` (the floor's own motion). The spectra come from the Welch
//! estimator of [`crate::estimate::welch`] (Hann, 50 % overlap, detrended segments), one
//! two-channel estimate per pair of channels. With `S_ab = E[conj(A) B]` per bin and
//! instruments `Z` (the inputs themselves in open loop; the recorded excitation and the base
//! in closed loop, where `V` is correlated with the payload sensor's noise through the law):
//!
//! `[G_v, G_b] = S_zu^-1 S_zy`, `S_zu[i][j] = S_{z_i u_j}`.
//!
//! The residual spectrum is `S_nn = S_yy - 2 Re(G^H S_uy) + G^H S_uu G`, corrected by
//! `K_e / (K_e - q)` for the `q` fitted inputs, the multiple coherence `1 - S_nn / S_yy`, and
//! the variance of each estimate (Bendat and Piersol, ch. 9, for `Z = U`; the instrumental
//! form for `Z != U`) `var G_i = S_nn [S_zu^-1 S_zz S_zu^-H]_ii / K_e`, `K_e = 1 /
//! psd_rel_std^2` the overlap-corrected number of averages. The coil current, when recorded,
//! is a second output on the same inputs.
//!
//! The record is cut to an even number of segments: with the coil multisine's period equal
//! to the segment (lines on bins) the window leaks each line into its neighbours, and the
//! cross terms between adjacent lines change sign from one half-overlapped segment to the
//! next, so they cancel exactly over an even count.

use realfft::num_complex::Complex;

use crate::estimate::welch::{averages_for, welch, WelchResult};

use super::record::Channels;
use super::IdentifyError;

type C = Complex<f64>;

/// Fewest Welch averages an estimate accepts: below 8 the coherence and the variance per bin
/// are themselves uncertain by more than a third (`1 / sqrt(8)`).
pub const MIN_AVERAGES: usize = 8;

/// The FRFs of a record, one entry per bin `k = 0 ..= N / 2`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Frfs {
    /// Bin frequencies, Hz.
    pub freqs_hz: Vec<f64>,
    /// Coil voltage to payload acceleration, m s^-2 / V: real, imaginary parts.
    pub coil_re: Vec<f64>,
    /// Imaginary part of the coil path.
    pub coil_im: Vec<f64>,
    /// Variance of the complex coil-path estimate `E|dG|^2`, (m s^-2 / V)^2.
    pub coil_var: Vec<f64>,
    /// Base to payload acceleration: real part (empty when the base is not an input).
    pub base_re: Vec<f64>,
    /// Imaginary part of the base path.
    pub base_im: Vec<f64>,
    /// Variance of the base-path estimate.
    pub base_var: Vec<f64>,
    /// Coil voltage to coil current (empty without the current), A / V.
    pub current_re: Vec<f64>,
    /// Imaginary part of the current path.
    pub current_im: Vec<f64>,
    /// Variance of the current-path estimate.
    pub current_var: Vec<f64>,
    /// Multiple coherence of the payload on the inputs, 0..1.
    pub coherence: Vec<f64>,
    /// Coil voltage PSD, V^2 / Hz.
    pub coil_psd: Vec<f64>,
    /// Base acceleration PSD, (m/s^2)^2 / Hz.
    pub base_psd: Vec<f64>,
    /// Segment length, samples.
    pub segment_len: usize,
    /// Welch averages used.
    pub averages: usize,
    /// Overlap-corrected averages `1 / psd_rel_std^2`.
    pub effective_averages: f64,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Bin spacing, Hz.
    pub resolution_hz: f64,
    /// Whether the excitation column was the instrument (closed-loop estimate).
    pub instrumental: bool,
}

impl Frfs {
    /// Coil path at bin `k`.
    pub fn coil(&self, k: usize) -> C {
        C::new(self.coil_re[k], self.coil_im[k])
    }
    /// Base path at bin `k` (NaN when the base is not an input).
    pub fn base(&self, k: usize) -> C {
        if self.base_re.is_empty() {
            C::new(f64::NAN, f64::NAN)
        } else {
            C::new(self.base_re[k], self.base_im[k])
        }
    }
    /// Current path at bin `k` (NaN without the current).
    pub fn current(&self, k: usize) -> C {
        if self.current_re.is_empty() {
            C::new(f64::NAN, f64::NAN)
        } else {
            C::new(self.current_re[k], self.current_im[k])
        }
    }
}

/// The cross spectra of channel pairs, computed once each.
struct Spectra<'a> {
    ch: Vec<&'a [f64]>,
    fs: f64,
    n: usize,
    cache: std::collections::HashMap<(usize, usize), WelchResult>,
}

impl<'a> Spectra<'a> {
    fn pair(&mut self, a: usize, b: usize) -> Result<&WelchResult, IdentifyError> {
        let key = (a.min(b), a.max(b));
        if !self.cache.contains_key(&key) {
            let r = welch(self.ch[key.0], self.ch[key.1], self.fs, self.n)
                .map_err(|e| IdentifyError::new(format!("spectral estimate: {e}")))?;
            self.cache.insert(key, r);
        }
        Ok(&self.cache[&key])
    }

    /// `S_ab[k] = E[conj(A) B]`.
    fn s(&mut self, a: usize, b: usize, k: usize) -> Result<C, IdentifyError> {
        if a == b {
            // The auto spectrum of `a` from any pair holding it; (a, a) is a valid pair.
            let r = self.pair(a, a)?;
            return Ok(C::new(r.sxx[k], 0.0));
        }
        let r = self.pair(a, b)?;
        let v = C::new(r.sxy_re[k], r.sxy_im[k]);
        Ok(if a < b { v } else { v.conj() })
    }
}

/// Inverse of a 1x1 or 2x2 complex matrix (row-major `q x q` in `m`); `None` when singular.
fn inverse(m: &[[C; 2]; 2], q: usize) -> Option<[[C; 2]; 2]> {
    let z = C::new(0.0, 0.0);
    if q == 1 {
        return (m[0][0].norm() > 0.0).then(|| [[m[0][0].inv(), z], [z, z]]);
    }
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let scale = m[0][0].norm() * m[1][1].norm() + m[0][1].norm() * m[1][0].norm();
    if det.norm().is_nan() || det.norm() <= 1e-12 * scale {
        return None;
    }
    let d = det.inv();
    Some([[m[1][1] * d, -m[0][1] * d], [-m[1][0] * d, m[0][0] * d]])
}

/// The first `len` samples.
fn head(x: &[f64], len: usize) -> &[f64] {
    &x[..len]
}

/// Estimate the FRFs of `ch` with segments of `segment_len` samples. `base_input`: the base
/// is the second input (else the coil path alone, the base motion counted as noise).
pub fn estimate(ch: &Channels, segment_len: usize, base_input: bool) -> Result<Frfs, IdentifyError> {
    let n = segment_len;
    let avail = averages_for(ch.len(), n);
    if avail < MIN_AVERAGES {
        return Err(IdentifyError::new(format!(
            "record is {:.1} s ({} samples): too short for {MIN_AVERAGES} averages of {n}-sample segments ({:.4} Hz \
             resolution); it needs at least {:.1} s",
            ch.duration_s(),
            ch.len(),
            ch.rate_hz / n as f64,
            ((MIN_AVERAGES + 1) * n / 2) as f64 / ch.rate_hz
        )));
    }
    // An even number of segments (module doc): (K + 1) N / 2 samples.
    let k_even = avail - avail % 2;
    let len = (k_even + 1) * n / 2;
    // Channel indices: 0 instrument (excitation or coil), 1 coil, 2 base, 3 payload, 4 current.
    let instrumental = ch.excitation_v.is_some();
    let mut list: Vec<&[f64]> = vec![
        head(ch.excitation_v.as_deref().unwrap_or(&ch.coil_v), len),
        head(&ch.coil_v, len),
        head(&ch.base_accel_mps2, len),
        head(&ch.payload_accel_mps2, len),
    ];
    if let Some(i) = &ch.coil_a {
        list.push(head(i, len));
    }
    let z0 = if instrumental { 0 } else { 1 };
    let has_current = ch.coil_a.is_some();
    let mut sp = Spectra { ch: list, fs: ch.rate_hz, n, cache: Default::default() };
    let bins = n / 2 + 1;
    let q = if base_input { 2 } else { 1 };
    let zs = [z0, 2];
    let us = [1usize, 2];
    let first = sp.pair(1, 3)?.clone();
    let k_eff = 1.0 / first.psd_rel_std.powi(2);
    let mut out = Frfs {
        freqs_hz: first.freqs_hz.clone(),
        coil_re: vec![f64::NAN; bins],
        coil_im: vec![f64::NAN; bins],
        coil_var: vec![f64::NAN; bins],
        base_re: if base_input { vec![f64::NAN; bins] } else { vec![] },
        base_im: if base_input { vec![f64::NAN; bins] } else { vec![] },
        base_var: if base_input { vec![f64::NAN; bins] } else { vec![] },
        current_re: if has_current { vec![f64::NAN; bins] } else { vec![] },
        current_im: if has_current { vec![f64::NAN; bins] } else { vec![] },
        current_var: if has_current { vec![f64::NAN; bins] } else { vec![] },
        coherence: vec![f64::NAN; bins],
        coil_psd: first.sxx.clone(),
        base_psd: sp.pair(2, 2)?.sxx.clone(),
        segment_len: n,
        averages: first.averages,
        effective_averages: k_eff,
        rate_hz: ch.rate_hz,
        resolution_hz: first.resolution_hz,
        instrumental,
    };
    let zero = C::new(0.0, 0.0);
    let outputs: Vec<usize> = if has_current { vec![3, 4] } else { vec![3] };
    // Bins 0 and 1 share the Hann main lobe of the removed mean: left NaN.
    for k in 2..bins {
        let mut szu = [[zero; 2]; 2];
        let mut szz = [[zero; 2]; 2];
        let mut suu = [[zero; 2]; 2];
        for i in 0..q {
            for j in 0..q {
                szu[i][j] = sp.s(zs[i], us[j], k)?;
                szz[i][j] = sp.s(zs[i], zs[j], k)?;
                suu[i][j] = sp.s(us[i], us[j], k)?;
            }
        }
        let Some(inv) = inverse(&szu, q) else { continue };
        // P = S_zu^-1 S_zz S_zu^-H: the variance factor.
        let mut p = [[zero; 2]; 2];
        for i in 0..q {
            for j in 0..q {
                let mut s = zero;
                for a in 0..q {
                    for b in 0..q {
                        s += inv[i][a] * szz[a][b] * inv[j][b].conj();
                    }
                }
                p[i][j] = s;
            }
        }
        for &o in &outputs {
            let mut szy = [zero; 2];
            let mut suy = [zero; 2];
            for i in 0..q {
                szy[i] = sp.s(zs[i], o, k)?;
                suy[i] = sp.s(us[i], o, k)?;
            }
            let syy = sp.s(o, o, k)?.re;
            let mut g = [zero; 2];
            for i in 0..q {
                for j in 0..q {
                    g[i] += inv[i][j] * szy[j];
                }
            }
            let mut snn = syy;
            for i in 0..q {
                snn -= 2.0 * (g[i].conj() * suy[i]).re;
                for j in 0..q {
                    snn += (g[i].conj() * suu[i][j] * g[j]).re;
                }
            }
            let snn = snn.max(0.0) * k_eff / (k_eff - q as f64).max(1.0);
            let var: Vec<f64> = (0..q).map(|i| snn * p[i][i].re / k_eff).collect();
            if o == 3 {
                out.coil_re[k] = g[0].re;
                out.coil_im[k] = g[0].im;
                out.coil_var[k] = var[0];
                if base_input {
                    out.base_re[k] = g[1].re;
                    out.base_im[k] = g[1].im;
                    out.base_var[k] = var[1];
                }
                out.coherence[k] = if syy > 0.0 { (1.0 - snn / syy).clamp(0.0, 1.0) } else { f64::NAN };
            } else {
                out.current_re[k] = g[0].re;
                out.current_im[k] = g[0].im;
                out.current_var[k] = var[0];
            }
        }
    }
    Ok(out)
}
