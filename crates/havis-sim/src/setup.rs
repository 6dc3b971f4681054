//! From a validated scenario to the pieces a run needs: plant, controller, gains.
//!
//! # Design
//! [`Setup::new`] resolves everything that is decided once per scenario: the sampling rate,
//! the sensors, the conditioning coefficients, the linear gains (tuned at the target
//! frequency on the controller's nominal model, or as given), the hybrid's linear law and its
//! network configuration, and the baselines' gains and configuration (skyhook, model-based
//! feedforward, filtered-x LMS), into the core's [`ControllerDesign`] (the registry the
//! digest scenario builds its controllers from too). [`Setup::plant`] and
//! [`Setup::controller`] then build a fresh plant and controller for any (mode, plant
//! variant, excitation); sweeps, traces, the CLI and the Python bindings all go through here.
//!
//! The plant model is mapped here once: [`loop_plant`] for the closed-form analysis,
//! [`Setup::plant_on`] and [`Setup::driven_plant_on`] for the simulated plant (a variant's or
//! a drawn one's parameters), and every closed loop is assembled by one function (the rig,
//! then the controller, told the noise of the sensors it runs with: [`for_sensors`]).

use havis_core::analysis::digital::{DigitalLoop, LoopPlant};
use havis_core::analysis::AnalysisError;
use havis_core::base_motion::AccelSource;
use havis_core::controller::feedforward::ModelFeedforward;
pub use havis_core::controller::registry::AnyController;
use havis_core::controller::registry::ControllerDesign;
use havis_core::excitation::{Excitation, START_PHASE_RAD};
use havis_core::plant::driven::DrivenPlant;
use havis_core::plant::{linear::LinearPlant, nonlinear::NonlinearPlant, rig::RigPlant, AnyPlant, Plant as CorePlant};
use havis_core::sim::{ClosedLoop, SensorConfig, SilRig};

use crate::config::{
    read_model_file, Design, DesignModel, GainsSpec, LinearLaw, Mode, Plant, PlantModel, PlantVariant, Scenario,
};
use crate::tuning::{tune, TunedGains};
use crate::Error;
use havis_core::params::PlantParams;

/// The plant for the closed-form analysis of the digital loop with parameters `p`: the rig
/// when the scenario simulates the rig, else the 1-DOF model (the nonlinear plant's
/// linearisation).
pub fn loop_plant(scenario: &Scenario, p: PlantParams) -> LoopPlant {
    match scenario.plant.model {
        PlantModel::Rig => LoopPlant::Rig(p, scenario.plant.base),
        _ => LoopPlant::OneDof(p),
    }
}

/// A closed loop of any plant and any controller.
pub type AnyLoop = ClosedLoop<AnyPlant, AnyController>;

/// Everything resolved once per scenario.
#[derive(Clone, Debug)]
pub struct Setup {
    /// The scenario it came from.
    pub scenario: Scenario,
    /// Sampling rate, Hz.
    pub fs_hz: f64,
    /// Sensors and converters.
    pub sensors: SensorConfig,
    /// Every mode's resolved configuration and the controllers' model (the core's registry:
    /// [`ControllerDesign::build`] gives any mode's controller).
    pub controllers: ControllerDesign,
    /// The tuning, when the gains were tuned.
    pub tuned: Option<TunedGains>,
    /// What the controllers are designed on when `[design] model` is not `"nominal"`.
    design: DesignSetups,
}

/// The setups of `[design]` (see [`crate::config::Design`]).
#[derive(Clone, Debug)]
enum DesignSetups {
    /// Every controller on the scenario's `[plant]`.
    Nominal,
    /// On the simulated plant: the drifted one resolved once, any other on demand.
    Truth(Box<Setup>),
    /// On a model file's `[plant]`, whatever is simulated.
    File(Box<Setup>),
}

impl Setup {
    /// Resolve a scenario (validated here again; tuning may fail with a message).
    pub fn new(scenario: &Scenario) -> Result<Self, Error> {
        scenario.validate()?;
        let fs = scenario.sampling.rate_hz;
        let cond = scenario.controller.conditioning.config(fs);
        let coeffs = cond.coefficients().map_err(Error::param("controller.conditioning."))?;
        let nominal = scenario.plant.params();
        let (linear_gains, tuned) = match scenario.controller.gains.spec() {
            GainsSpec::Fixed(g) => (g, None),
            GainsSpec::TuneAt(f) => {
                // Tuned on the controller's model: the nominal plant, of the configured kind.
                let t = tune(&loop_plant(scenario, nominal), &cond, f, nominal.voltage_limit_v)
                    .map_err(|e| crate::tuning::blame(&nominal, f, e))?;
                (t.gains, Some(t))
            }
        };
        let net = &scenario.controller.hybrid_paper;
        let settings = scenario.controller.settings(scenario.seed, nominal.voltage_limit_v);
        let mass = LinearLaw::Mass.apply(&linear_gains);
        let feedforward_gains =
            ModelFeedforward::for_plant(&nominal).map_err(Error::param("plant."))?.with_mass_feedback(&mass);
        let controllers = ControllerDesign {
            coeffs,
            plant: nominal,
            model: loop_plant(scenario, nominal),
            hybrid_paper_gains: net.linear_law.apply(&linear_gains),
            linear_gains,
            feedforward_gains,
            fxlms_gains: mass,
            settings,
        };
        Ok(Self {
            scenario: scenario.clone(),
            fs_hz: fs,
            sensors: scenario.sensors.config(scenario.seed),
            controllers,
            tuned,
            design: match &scenario.design.model {
                DesignModel::Nominal => DesignSetups::Nominal,
                DesignModel::Truth => {
                    let p = scenario.plant.params_for(PlantVariant::Drifted);
                    DesignSetups::Truth(Box::new(Self::designed(
                        scenario,
                        Plant { params: p, ..scenario.plant.clone() },
                    )?))
                }
                DesignModel::File(path) => {
                    let plant = read_model_file(std::path::Path::new(path)).map_err(Error::Config)?;
                    DesignSetups::File(Box::new(Self::designed(scenario, plant)?))
                }
            },
        })
    }

    /// The setup of `scenario` with `plant` as its `[plant]` and the nominal design.
    fn designed(scenario: &Scenario, plant: Plant) -> Result<Self, Error> {
        let mut s = scenario.clone();
        s.plant = plant;
        s.design = Design::default();
        Self::new(&s)
    }

    /// The design model's name (`"nominal"`, `"truth"` or the model file's path).
    pub fn design_name(&self) -> &str {
        self.scenario.design.model.as_str()
    }

    /// The setup whose controllers run on the simulated plant `truth`: this one for the
    /// nominal design, the model file's, or one designed on `truth` itself.
    pub fn design_for(&self, truth: &PlantParams) -> Result<std::borrow::Cow<'_, Setup>, Error> {
        use std::borrow::Cow;
        Ok(match &self.design {
            DesignSetups::Nominal => Cow::Borrowed(self),
            DesignSetups::File(s) => Cow::Borrowed(s.as_ref()),
            DesignSetups::Truth(drifted) => {
                if *truth == self.scenario.plant.params() {
                    Cow::Borrowed(self)
                } else if *truth == drifted.scenario.plant.params() {
                    Cow::Borrowed(drifted.as_ref())
                } else {
                    Cow::Owned(Self::designed(&self.scenario, Plant { params: *truth, ..self.scenario.plant.clone() })?)
                }
            }
        })
    }

    /// A fresh controller for a mode on the simulated plant `truth`, designed on the
    /// `[design]` model ([`Setup::design_for`]).
    pub fn controller_on(&self, mode: Mode, truth: &PlantParams) -> Result<AnyController, Error> {
        self.design_for(truth)?.controller(mode)
    }

    /// This setup with another design model (the oracle's: `DesignModel::Truth`).
    pub fn with_design(&self, model: DesignModel) -> Result<Self, Error> {
        let mut s = self.scenario.clone();
        s.design = Design { model };
        Self::new(&s)
    }

    /// The reference excitation of the sweep at `freq_hz` (its amplitude rule, starting at
    /// the top of the stroke).
    pub fn excitation(&self, freq_hz: f64) -> Excitation {
        Excitation { amplitude_m: self.scenario.sweep.amplitude_m(freq_hz), freq_hz, phase_rad: START_PHASE_RAD }
    }

    /// A fresh plant of the configured model for a variant.
    pub fn plant(&self, variant: PlantVariant, e: Excitation) -> Result<AnyPlant, Error> {
        self.plant_on(&self.scenario.plant.params_for(variant), e)
    }

    /// [`Setup::plant`] with the parameters `p` (a drawn plant of `[uncertainty]`).
    pub fn plant_on(&self, p: &PlantParams, e: Excitation) -> Result<AnyPlant, Error> {
        let fs = self.fs_hz;
        let plant = match self.scenario.plant.model {
            PlantModel::Linear => AnyPlant::Linear(LinearPlant::new(p, fs, e).map_err(Error::param("plant."))?),
            PlantModel::Nonlinear => {
                AnyPlant::Nonlinear(NonlinearPlant::new(p, fs, e).map_err(Error::param("plant."))?)
            }
            PlantModel::Rig => {
                AnyPlant::Rig(RigPlant::new(p, &self.scenario.plant.base, fs, e).map_err(Error::param("plant."))?)
            }
        };
        Ok(plant)
    }

    /// A fresh controller for a mode ([`ControllerDesign::build`]; an error names the
    /// mode's section, [`ControllerDesign::section`]).
    pub fn controller(&self, mode: Mode) -> Result<AnyController, Error> {
        self.controllers.build(mode).map_err(Error::param(ControllerDesign::section(mode)))
    }

    /// A fresh closed loop.
    pub fn closed_loop(&self, mode: Mode, variant: PlantVariant, e: Excitation) -> Result<AnyLoop, Error> {
        let p = self.scenario.plant.params_for(variant);
        assemble(self.plant_on(&p, e)?, self.sensors, || self.controller_on(mode, &p))
    }

    /// A fresh closed loop on a plant of parameters `p` (a drawn plant) seen through
    /// `sensors`, its controller for `mode` the one `design` builds (this setup, or the
    /// [`Setup::design_for`] of `p`, resolved once for every point of a run).
    pub fn closed_loop_on(
        &self,
        design: &Setup,
        mode: Mode,
        p: &PlantParams,
        sensors: SensorConfig,
        e: Excitation,
    ) -> Result<AnyLoop, Error> {
        assemble(self.plant_on(p, e)?, sensors, || design.controller(mode))
    }

    /// A fresh plant of the configured model driven by a base-acceleration `source` built for
    /// [`Setup::node_rate_hz`] (`[evaluate] substeps` nodes per period).
    pub fn driven_plant<S: AccelSource>(&self, variant: PlantVariant, source: S) -> Result<DrivenPlant<S>, Error> {
        self.driven_plant_on(&self.scenario.plant.params_for(variant), source)
    }

    /// [`Setup::driven_plant`] with the parameters `p` (a drawn plant of `[uncertainty]`).
    pub fn driven_plant_on<S: AccelSource>(&self, p: &PlantParams, source: S) -> Result<DrivenPlant<S>, Error> {
        let (fs, n) = (self.fs_hz, self.scenario.evaluate.substeps);
        match self.scenario.plant.model {
            PlantModel::Linear => DrivenPlant::linear(p, fs, n, source),
            PlantModel::Nonlinear => DrivenPlant::nonlinear(p, fs, n, source),
            PlantModel::Rig => DrivenPlant::rig(p, &self.scenario.plant.base, fs, n, source),
        }
        .map_err(Error::param("plant."))
    }

    /// Node rate of the driven plants, Hz.
    pub fn node_rate_hz(&self) -> f64 {
        self.fs_hz * self.scenario.evaluate.substeps as f64
    }

    /// The sensors of a broadband evaluation (`[evaluate] sensors`).
    pub fn evaluation_sensors(&self) -> SensorConfig {
        self.scenario.evaluate.sensors.config(self.sensors, self.fs_hz)
    }

    /// A fresh closed loop on a driven plant, with `sensors` (the scenario's,
    /// [`Setup::sensors`], or an evaluation's, [`Setup::evaluation_sensors`]).
    pub fn driven_loop<S: AccelSource>(
        &self,
        mode: Mode,
        variant: PlantVariant,
        source: S,
        sensors: SensorConfig,
    ) -> Result<ClosedLoop<DrivenPlant<S>, AnyController>, Error> {
        self.driven_loop_on(mode, &self.scenario.plant.params_for(variant), source, sensors)
    }

    /// [`Setup::driven_loop`] on a plant of parameters `truth`, its controller designed on the
    /// `[design]` model ([`Setup::controller_on`]).
    pub fn driven_loop_on<S: AccelSource>(
        &self,
        mode: Mode,
        truth: &PlantParams,
        source: S,
        sensors: SensorConfig,
    ) -> Result<ClosedLoop<DrivenPlant<S>, AnyController>, Error> {
        assemble(self.driven_plant_on(truth, source)?, sensors, || self.controller_on(mode, truth))
    }

    /// The digital loop of `mode`'s fixed law ([`ControllerDesign::fixed_law`]) of the
    /// controllers `design` designed (this setup, or a [`Setup::design_for`]), through their
    /// conditioning, on the plant `p` of this scenario's model ([`loop_plant`]).
    pub fn fixed_law_loop(&self, design: &Setup, mode: Mode, p: PlantParams) -> Result<DigitalLoop, AnalysisError> {
        let c = &design.controllers;
        DigitalLoop::new(&loop_plant(&self.scenario, p), &c.coeffs, &c.fixed_law(mode))
    }

    /// A line for every (controller, plant variant) whose linear loop is unstable at the
    /// sample instants ([`DigitalLoop::stability`] of every mode's
    /// [`ControllerDesign::fixed_law`] that has a [`ControllerDesign::fixed_law_name`], in
    /// the order of `Mode::ALL`, on the configured plant model). Empty when every loop is
    /// stable. A sweep of an unstable loop still runs (it saturates), but its |T| is not a
    /// steady state.
    pub fn instability_warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        for variant in [PlantVariant::Nominal, PlantVariant::Drifted] {
            let p = self.scenario.plant.params_for(variant);
            for mode in Mode::ALL {
                let Some(name) = ControllerDesign::fixed_law_name(mode) else { continue };
                match self.fixed_law_loop(self, mode, p) {
                    Ok(l) => {
                        let st = l.stability();
                        if !st.stable {
                            out.push(format!(
                                "the {name} loop is UNSTABLE on the {} plant (spectral radius {:.6}): its |T| is not a steady state",
                                variant.as_str(),
                                1.0 + st.margin
                            ));
                        }
                    }
                    Err(e) => out.push(format!("the {name} loop on the {} plant: {e}", variant.as_str())),
                }
            }
        }
        out
    }

    /// Samples in `seconds` at the sampling rate (rounded).
    pub fn samples(&self, seconds: f64) -> u64 {
        (seconds * self.fs_hz).round() as u64
    }
}

/// `plant` seen through `sensors`, closed by `controller` told their noise ([`for_sensors`]):
/// every closed loop of a scenario. The controller is built after the rig, so a plant's or
/// the sensors' error comes first.
fn assemble<P: CorePlant>(
    plant: P,
    sensors: SensorConfig,
    controller: impl FnOnce() -> Result<AnyController, Error>,
) -> Result<ClosedLoop<P, AnyController>, Error> {
    let rig = SilRig::new(plant, sensors).map_err(Error::param("sensors."))?;
    Ok(ClosedLoop::new(rig, for_sensors(controller()?, &sensors)))
}

/// `c` told the sensors it runs with ([`AnyController::set_sensors`]): every loop of a
/// scenario is assembled through here, so the default hybrid's estimator removes the noise of
/// the sensors it sees (the scenario's, an evaluation's, a drawn plant's) and regresses the
/// voltage their DAC puts out.
pub fn for_sensors(mut c: AnyController, sensors: &SensorConfig) -> AnyController {
    c.set_sensors(sensors);
    c
}
