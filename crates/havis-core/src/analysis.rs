//! Closed-loop analysis: transmissibility, poles and stability.
//!
//! # Design
//! - [`continuous`]: the paper's analog loop, eqs. (20), (22), (24): the closed-form
//!   polynomial ratio and, independently, a direct solve of the plant's state-space model
//!   with the feedback law; poles from the characteristic polynomial.
//! - [`digital`]: the loop as it runs: conditioning filters, sampling, the one-sample command
//!   delay and the DAC's zero-order hold, exact at the sample instants; stability from the
//!   eigenvalues of the closed-loop transition matrix.
//! - [`lockin`]: single-bin DFT estimation of a sinusoid's complex amplitude, the measurement
//!   both the tests and the sweeps use.
//!
//! Analysis is `f64` and runs when a gain set is inspected, never in the per-sample path.
//!
//! Every iterative routine here has an iteration cap and looks at its inputs and outputs
//! for non-finite values: balancing ([`balance`], [`MAX_BALANCE_SWEEPS`]), the QR iteration
//! of the eigenvalue solver ([`eigenvalues`], [`MAX_QR_ITERATIONS`]), the matrix exponential
//! ([`crate::lti::try_expm_and_integral`]) and the window search of [`lockin`]. A routine
//! that cannot finish says so with an [`AnalysisError`]; none spins and none hands back NaN
//! as a result. A verdict that two independent methods disagree on is an error too.

pub mod continuous;
pub mod digital;
pub mod lockin;

use core::fmt;

use nalgebra::allocator::Allocator;
use nalgebra::{Const, DefaultAllocator, DimDiff, DimSub, SMatrix, U1};

use crate::controller::gains::GainRangeError;
use crate::lti::LtiError;
use crate::params::ParamError;
use crate::Complex;

/// Why an analysis gave no result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AnalysisError {
    /// A plant or conditioning parameter was refused.
    Param(ParamError),
    /// A gain is outside its range on this plant.
    Gain(GainRangeError),
    /// Discretising the plant failed.
    Lti(LtiError),
    /// A matrix or polynomial the analysis built holds a non-finite value.
    NonFinite {
        /// What held it.
        what: &'static str,
    },
    /// An iteration hit its cap without converging.
    NoConvergence {
        /// Which iteration.
        what: &'static str,
        /// Its cap.
        iterations: usize,
    },
    /// The characteristic polynomial degenerates (its leading coefficient is exactly zero).
    Degenerate {
        /// What degenerated.
        what: &'static str,
    },
    /// Two independent stability computations disagree: no verdict is given.
    Disagreement {
        /// Right-half-plane roots by Routh-Hurwitz on the characteristic polynomial.
        routh_hurwitz: usize,
        /// Right-half-plane eigenvalues of the closed-loop state matrix.
        state_space: usize,
        /// Right-half-plane roots of the polynomial from its companion matrix.
        companion: usize,
    },
    /// The eigenvalues do not add up to the matrix's trace (a failed eigen-solve).
    InconsistentEigenvalues {
        /// Sum of the eigenvalues.
        sum: f64,
        /// Trace of the matrix.
        trace: f64,
    },
}

impl fmt::Display for AnalysisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Param(e) => write!(f, "{e}"),
            Self::Gain(e) => write!(f, "{e}"),
            Self::Lti(e) => write!(f, "{e}"),
            Self::NonFinite { what } => write!(f, "the {what} holds a non-finite value (overflow): no result"),
            Self::NoConvergence { what, iterations } => {
                write!(f, "the {what} did not converge within {iterations} iterations: no result")
            }
            Self::Degenerate { what } => write!(f, "{what}: no stability verdict"),
            Self::Disagreement { routh_hurwitz, state_space, companion } => write!(
                f,
                "the stability computations disagree (right-half-plane roots: {routh_hurwitz} by Routh-Hurwitz, \
                 {state_space} by the state-space eigenvalues, {companion} by the companion matrix): no verdict"
            ),
            Self::InconsistentEigenvalues { sum, trace } => write!(
                f,
                "the eigenvalues (sum {sum:e}) do not add up to the trace ({trace:e}) of the closed-loop matrix: \
                 no verdict"
            ),
        }
    }
}

impl core::error::Error for AnalysisError {}

impl From<ParamError> for AnalysisError {
    fn from(e: ParamError) -> Self {
        Self::Param(e)
    }
}

impl From<GainRangeError> for AnalysisError {
    fn from(e: GainRangeError) -> Self {
        Self::Gain(e)
    }
}

impl From<LtiError> for AnalysisError {
    fn from(e: LtiError) -> Self {
        Self::Lti(e)
    }
}

/// Cap on balancing sweeps. Parlett-Reinsch balancing with radix 2 typically settles in a
/// handful of sweeps (each sweep at least halves the worst row/column norm ratio it touches);
/// 100 sweeps is far beyond what any finite 16x16 matrix needs. Stopping at the cap is not an
/// error: every sweep is an exact similarity, so a partly balanced matrix has the same
/// eigenvalues, only less accurately computed.
pub const MAX_BALANCE_SWEEPS: usize = 100;

/// Cap on QR iterations of the eigenvalue solver, per eigenvalue. LAPACK's `dhseqr` allows 30
/// per eigenvalue; the analysis's 16-state matrices with filter poles clustered at one point
/// get 20x that. (The cap of 10 000 for 16 states is what the digital analysis always used.)
pub const QR_ITERATIONS_PER_EIGENVALUE: usize = 625;

/// The QR iteration cap of an `n x n` matrix.
pub const fn max_qr_iterations(n: usize) -> usize {
    QR_ITERATIONS_PER_EIGENVALUE * n
}

/// [`max_qr_iterations`] of the 16-state digital loop.
pub const MAX_QR_ITERATIONS: usize = max_qr_iterations(16);

/// Relative deflation tolerance of the QR iteration (a few units of `f64` rounding).
const QR_EPS: f64 = 1e-15;

/// Parlett-Reinsch balancing: a diagonal similarity `D^-1 M D` (powers of two, so exact)
/// that makes each row and column comparable in norm. Large gains couple states of very
/// different scales (metres against volts); unbalanced, the QR iteration may not converge.
///
/// Refuses a matrix with a non-finite entry (the loop that balanced it could never settle),
/// and stops after [`MAX_BALANCE_SWEEPS`] sweeps. Each scaling factor is computed directly
/// as a power of two from the norms' ratio (no inner search loop), and a scaling that would
/// overflow an entry is skipped.
pub fn balance<const N: usize>(mut m: SMatrix<f64, N, N>) -> Result<SMatrix<f64, N, N>, AnalysisError> {
    if m.iter().any(|x| !x.is_finite()) {
        return Err(AnalysisError::NonFinite { what: "matrix to balance" });
    }
    for _ in 0..MAX_BALANCE_SWEEPS {
        let mut converged = true;
        for i in 0..N {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..N {
                if j != i {
                    c += libm::fabs(m[(j, i)]);
                    r += libm::fabs(m[(i, j)]);
                }
            }
            if !(c > 0.0 && r > 0.0 && c.is_finite() && r.is_finite()) {
                continue;
            }
            // f = 2^e with e = round(log2(r / c) / 2), so that c f and r / f are balanced.
            let e = libm::round(0.5 * (libm::log2(r) - libm::log2(c)));
            if e == 0.0 || !e.is_finite() {
                continue;
            }
            let e = e.clamp(-500.0, 500.0);
            let f = libm::exp2(e);
            // Parlett-Reinsch's rule: scale only if it reduces the row + column norm by 5 %.
            if c * f + r / f >= 0.95 * (c + r) {
                continue;
            }
            let fits = (0..N).all(|j| (m[(j, i)] * f).is_finite() && (m[(i, j)] / f).is_finite());
            if !fits {
                continue;
            }
            converged = false;
            for j in 0..N {
                m[(i, j)] /= f;
                m[(j, i)] *= f;
            }
        }
        if converged {
            break;
        }
    }
    Ok(m)
}

/// The states whose eigenvalue is isolated by the matrix's structure, as in the permutation
/// step of LAPACK's `dgebal`: repeatedly, a row whose off-diagonal entries vanish on the
/// remaining states, then a column likewise. A permutation would bring the matrix to block
/// triangular form `[[T1, X, Y], [0, B, Z], [0, 0, T2]]` with `T1`, `T2` triangular over the
/// isolated states, so its eigenvalues are their diagonal entries and those of `B`, the
/// principal submatrix of the rest. Returns `true` for the states of `B`. At most `N`
/// removals per pass; no iteration can run longer.
pub fn active_states<const N: usize>(m: &SMatrix<f64, N, N>) -> [bool; N] {
    let mut active = [true; N];
    for by_rows in [true, false] {
        for _ in 0..N {
            let isolated = (0..N).find(|&j| {
                active[j] && (0..N).all(|o| o == j || !active[o] || if by_rows { m[(j, o)] } else { m[(o, j)] } == 0.0)
            });
            match isolated {
                Some(j) => active[j] = false,
                None => break,
            }
        }
    }
    active
}

/// Eigenvalues of a real square matrix: finiteness check, isolation of the eigenvalues the
/// structure gives exactly ([`active_states`]: their couplings to the rest, which cannot move
/// any eigenvalue, are dropped, so that a huge feed-forward entry does not swamp the others
/// in rounding, and the rest is permuted into one leading block), [`balance`], then the Schur
/// decomposition with at most [`max_qr_iterations`] QR iterations. Cross-checked: the
/// eigenvalues must add up to the trace (to rounding), else the solve is refused. The
/// eigenvalues come in no particular order.
pub fn eigenvalues<const N: usize>(m: &SMatrix<f64, N, N>) -> Result<[Complex<f64>; N], AnalysisError>
where
    Const<N>: DimSub<U1>,
    DefaultAllocator: Allocator<Const<N>, DimDiff<Const<N>, U1>> + Allocator<DimDiff<Const<N>, U1>>,
{
    if m.iter().any(|x| !x.is_finite()) {
        return Err(AnalysisError::NonFinite { what: "matrix whose eigenvalues are sought" });
    }
    // The active states first, then the isolated ones on the diagonal alone: the QR
    // iteration then deflates the isolated ones at once and never mixes them back in.
    let active = active_states(m);
    let mut order = [0usize; N];
    let mut k = 0;
    for want in [true, false] {
        for (i, &a) in active.iter().enumerate() {
            if a == want {
                order[k] = i;
                k += 1;
            }
        }
    }
    let mut reduced = SMatrix::<f64, N, N>::zeros();
    for (r, &i) in order.iter().enumerate() {
        for (c, &j) in order.iter().enumerate() {
            if i == j || (active[i] && active[j]) {
                reduced[(r, c)] = m[(i, j)];
            }
        }
    }
    let b = balance(reduced)?;
    let cap = max_qr_iterations(N);
    let schur = nalgebra::linalg::Schur::try_new(b, QR_EPS, cap)
        .ok_or(AnalysisError::NoConvergence { what: "eigenvalue (QR) iteration", iterations: cap })?;
    let ev = schur.complex_eigenvalues();
    let mut out = [Complex::new(0.0f64, 0.0); N];
    for i in 0..N {
        out[i] = ev[i];
    }
    if out.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
        return Err(AnalysisError::NonFinite { what: "eigenvalues" });
    }
    // Trace check: the sum of the eigenvalues equals the sum of the diagonal (unchanged by
    // balancing). The solver's backward error is about eps |B| per entry, so the sum is good
    // to about N eps |B|; 1e3 N eps |B| leaves room and still catches a failed solve.
    let trace: f64 = (0..N).map(|i| b[(i, i)]).sum();
    let sum: f64 = out.iter().map(|z| z.re).sum();
    let norm = b.iter().map(|x| libm::fabs(*x)).fold(0.0, f64::max);
    if libm::fabs(sum - trace) > 1e3 * N as f64 * f64::EPSILON * norm * N as f64 {
        return Err(AnalysisError::InconsistentEigenvalues { sum, trace });
    }
    Ok(out)
}

/// Stability verdict of a closed loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stability {
    /// `true` when every pole is strictly inside the stability region.
    pub stable: bool,
    /// Continuous loop: the largest real part of the poles, rad/s. Digital loop: the
    /// spectral radius minus one (both negative when stable).
    pub margin: f64,
}

/// `|z|` without relying on a `Float` implementation.
pub fn abs(z: Complex<f64>) -> f64 {
    libm::hypot(z.re, z.im)
}

/// The largest value of `t(f)` on the grid `start, start + step, ..., stop` (inclusive,
/// at most 1e6 points): `(f_peak, t_peak)`.
pub fn peak_on_grid(start: f64, stop: f64, step: f64, mut t: impl FnMut(f64) -> f64) -> (f64, f64) {
    let n = grid_len(start, stop, step);
    let mut best = (start, f64::NEG_INFINITY);
    for i in 0..n {
        let f = start + i as f64 * step;
        let v = t(f);
        if v > best.1 {
            best = (f, v);
        }
    }
    best
}

/// Number of points of the inclusive grid `start:stop:step` (0 if it is empty or invalid),
/// tolerant to rounding at the end point, capped at 1e6.
pub fn grid_len(start: f64, stop: f64, step: f64) -> usize {
    if !(start.is_finite() && stop.is_finite() && step.is_finite()) || step <= 0.0 || stop < start {
        return 0;
    }
    let n = libm::floor((stop - start) / step + 1e-9) as usize + 1;
    n.min(1_000_000)
}
