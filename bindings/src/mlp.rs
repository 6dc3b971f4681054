//! `havis.Mlp`: the controller's fixed-size network (`havis_core::nn::Mlp`) from Python.
//!
//! # Design
//! The core network's sizes are const generics, so the binding offers a closed set of sizes
//! ([`SIZES`]: the reference 70 -> 16 and a larger 140 -> 32), each a boxed `Mlp<I, H>` in
//! one enum; every method dispatches with [`with_net!`] to the same core code the controller
//! runs. Weights cross as flat float32 arrays in the core's order (`weights_flat`).

use havis_core::controller::hybrid_paper::HybridPaperConfig;
use havis_core::nn::mlp::{Mlp as CoreMlp, MlpLimits, StepError};
use havis_sim::config::DEFAULT_SEED;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::args;

/// Supported `(inputs, hidden)` sizes: the reference (7 signals x 10 taps, 16 hidden units)
/// and twice it (7 x 20 taps, 32 hidden units).
pub const SIZES: [(usize, usize); 2] = [(70, 16), (140, 32)];

enum Net {
    Reference(Box<CoreMlp<70, 16>>),
    Large(Box<CoreMlp<140, 32>>),
}

/// Run `$body` with `$n` bound to the concrete network and `$I` to its input count.
macro_rules! with_net {
    ($net:expr, $n:ident, $I:ident => $body:expr) => {
        match $net {
            Net::Reference($n) => {
                const $I: usize = 70;
                $body
            }
            Net::Large($n) => {
                const $I: usize = 140;
                $body
            }
        }
    };
}

/// Mlp(inputs=70, hidden=16, seed=1, weight_max=32.0, output_max=20.0, learn_biases=True)
///
/// The hybrid controller's network: inputs -> hidden tanh units -> one linear output (volts),
/// havis_core::nn::Mlp. Sizes: (70, 16) (the reference, 7 signals x 10 taps) or (140, 32).
/// Initial weights from `seed` (w1 ~ U(-1,1)/sqrt(inputs), biases and w2 zero: output 0).
/// Every weight is kept within +/- weight_max, the output within +/- output_max (the
/// actuator limit, 20 V). learn_biases: train b1, b2 too (the core's default; the hybrid
/// controller switches it off).
///
/// Learning (feedback-error learning, NLMS step): train_step(x, error, lr) does
/// w += lr * error * g / ||g||^2 with g = dV_N/dw at x, so the output for x moves by about
/// lr * error.
#[pyclass(module = "havis")]
pub struct Mlp {
    net: Net,
    inputs: usize,
    hidden: usize,
}

fn step_error(e: StepError) -> PyErr {
    PyValueError::new_err(match e {
        StepError::NonFinite => "train_step: non-finite error, learning rate or gradient scale (weights unchanged)",
        StepError::NoForward => "train_step: the forward pass on x was non-finite (NaN/Inf in x or the weights)",
    })
}

fn input<const I: usize>(x: &Bound<'_, PyAny>) -> PyResult<[f32; I]> {
    let v: Vec<f32> = args::vector(x, "x")?;
    let n = v.len();
    v.try_into().map_err(|_| PyValueError::new_err(format!("x: expected {I} values (the network's inputs), got {n}")))
}

#[pymethods]
impl Mlp {
    #[new]
    #[pyo3(signature = (inputs=70, hidden=16, seed=DEFAULT_SEED, weight_max=HybridPaperConfig::DEFAULT.weight_max, output_max=20.0, learn_biases=true))]
    fn new(
        inputs: usize,
        hidden: usize,
        seed: u64,
        weight_max: f32,
        output_max: f32,
        learn_biases: bool,
    ) -> PyResult<Self> {
        let limits = MlpLimits::new(weight_max, output_max).map_err(|e| PyValueError::new_err(format!("Mlp: {e}")))?;
        let net = match (inputs, hidden) {
            (70, 16) => Net::Reference(Box::new(CoreMlp::seeded(seed, limits).with_bias_learning(learn_biases))),
            (140, 32) => Net::Large(Box::new(CoreMlp::seeded(seed, limits).with_bias_learning(learn_biases))),
            _ => {
                let s: Vec<String> = SIZES.iter().map(|(i, h)| format!("({i}, {h})")).collect();
                return Err(PyValueError::new_err(format!(
                    "Mlp(inputs={inputs}, hidden={hidden}): supported (inputs, hidden) sizes are {}",
                    s.join(", ")
                )));
            }
        };
        Ok(Self { net, inputs, hidden })
    }

    /// Number of inputs.
    #[getter]
    fn inputs(&self) -> usize {
        self.inputs
    }
    /// Number of hidden units.
    #[getter]
    fn hidden(&self) -> usize {
        self.hidden
    }
    /// Number of weights, hidden*inputs + 2*hidden + 1.
    #[getter]
    fn params(&self) -> usize {
        self.hidden * self.inputs + 2 * self.hidden + 1
    }
    /// Weight bound: every weight stays within +/- weight_max.
    #[getter]
    fn weight_max(&self) -> f32 {
        with_net!(&self.net, n, _I => n.limits().weight_max())
    }
    /// Output bound, V.
    #[getter]
    fn output_max(&self) -> f32 {
        with_net!(&self.net, n, _I => n.limits().output_max())
    }

    /// weights() -> numpy float32 array of length params: w1 row-major ([hidden][inputs]:
    /// all inputs of hidden unit 0 first), then b1 (hidden), w2 (hidden), b2.
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let w: Vec<f32> = with_net!(&self.net, n, _I => n.weights_flat().collect());
        PyArray1::from_vec(py, w)
    }

    /// set_weights(w): load weights in the order of weights() (converted to float32).
    /// ValueError unless len(w) == params and every value is finite and within +/- weight_max.
    fn set_weights(&mut self, w: &Bound<'_, PyAny>) -> PyResult<()> {
        let v: Vec<f32> = args::vector(w, "set_weights")?;
        let expected = self.params();
        if v.len() != expected {
            return Err(PyValueError::new_err(format!(
                "set_weights: expected {expected} values (hidden*inputs + 2*hidden + 1 = {}*{} + 2*{} + 1), got {}",
                self.hidden,
                self.inputs,
                self.hidden,
                v.len()
            )));
        }
        with_net!(&mut self.net, n, _I => n.set_weights_flat(&v))
            .map_err(|e| PyValueError::new_err(format!("set_weights: {e}")))
    }

    /// forward(x) -> float: the output V_N (volts, clamped to +/- output_max) for the input
    /// array x of length inputs; NaN if x or a weight is non-finite.
    fn forward(&mut self, x: &Bound<'_, PyAny>) -> PyResult<f32> {
        with_net!(&mut self.net, n, I => Ok(n.forward(&input::<I>(x)?)))
    }

    /// forward_error_bound(x) -> float: bound on how far forward(x) can be from the same
    /// network evaluated exactly, volts (the first layer runs in q15 fixed point: inputs
    /// with 11 fraction bits, each weight row with its own scale; the float rest of the
    /// pass adds a few 1e-7 relative). NaN if a weight is non-finite.
    fn forward_error_bound(&mut self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        with_net!(&mut self.net, n, I => Ok(n.forward_error_bound(&input::<I>(x)?)))
    }

    /// train_step(x, error, lr) -> float: one learning step on x with the error signal
    /// `error` (volts; V_L in the controller) and step size lr (fraction of the error
    /// corrected, 0 < lr < 2 is the stable NLMS range); returns the network's new output on x.
    /// Weights move by lr * error * g / ||g||^2, g = dV_N/dw at x (then clamped to
    /// +/- weight_max); no step when the output is clamped and the error pushes further.
    fn train_step(&mut self, x: &Bound<'_, PyAny>, error: f32, lr: f32) -> PyResult<f32> {
        if !(lr.is_finite() && lr > 0.0 && lr < 2.0) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "lr = {lr}: must be in (0, 2), the stable NLMS range"
            )));
        }
        if !error.is_finite() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "error = {error}: non-finite, must be finite"
            )));
        }
        with_net!(&mut self.net, n, I => {
            let x = input::<I>(x)?;
            n.forward(&x);
            n.backward_update(error, lr).map_err(step_error)?;
            Ok(n.forward(&x))
        })
    }

    fn __repr__(&self) -> String {
        format!("havis.Mlp(inputs={}, hidden={}, params={})", self.inputs, self.hidden, self.params())
    }
}
