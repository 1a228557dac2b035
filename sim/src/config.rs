//! The model parameters of a scenario file: the `[wind]`, `[channel]` and `[sensors]` tables
//! (and the per-device shadow sectors), with their defaults and range checks.
//!
//! These are plain data at the bottom of the crate: `scenario` embeds them in the file schema
//! and each model (`world`, `channel`, `sensors`) is built from its own table, so this module
//! imports no other module of the crate.

use serde::Deserialize;
use ultraspot_protocol::{UavId, WIWI_WAVELENGTH_M};

/// Wind gusts as a random offset of the UAV from its route (the position hold of a real
/// autopilot never quite cancels them). Horizontal axes are independent.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Standard deviation of the east and of the north offset, m.
    pub horizontal_rms_m: f64,
    /// Standard deviation of the vertical offset, m.
    pub vertical_rms_m: f64,
    /// Correlation time of the offset, s.
    pub correlation_time_s: f64,
    /// No gust component is faster than this, Hz (keeps the implied tilt small).
    pub max_frequency_hz: f64,
    /// Cosines summed per axis; more is closer to Gaussian.
    pub components: usize,
    /// α of the wind's power law with height, U(z) ∝ z^α: 1/7 over open, flat land (the
    /// Hellmann exponent of a neutral atmosphere). The gust offsets above are those at
    /// [`WindConfig::reference_altitude_m`]; a UAV higher up is pushed harder, the offset
    /// growing with the drag of the wind, U², so by (z / z_ref)^{2α}: at 100 m 1.22× the
    /// offset at 50 m, at 75 m 1.12×. 0: the same wind at every height.
    pub shear_exponent: f64,
    /// Height above the origin at which the offsets above hold, m.
    pub reference_altitude_m: f64,
}

impl Default for WindConfig {
    fn default() -> Self {
        WindConfig {
            horizontal_rms_m: 0.15,
            vertical_rms_m: 0.05,
            correlation_time_s: 3.0,
            max_frequency_hz: 0.5,
            components: 16,
            shear_exponent: 1.0 / 7.0,
            reference_altitude_m: 50.0,
        }
    }
}

impl WindConfig {
    /// A calm: no offset at all (ground stations, the anechoic chamber).
    pub fn calm() -> Self {
        WindConfig { horizontal_rms_m: 0.0, vertical_rms_m: 0.0, ..WindConfig::default() }
    }

    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((f.to_owned(), p.to_owned()));
        if !(self.horizontal_rms_m >= 0.0 && self.horizontal_rms_m.is_finite()) {
            return bad("horizontal_rms_m", "must be ≥ 0 m");
        }
        if !(self.vertical_rms_m >= 0.0 && self.vertical_rms_m.is_finite()) {
            return bad("vertical_rms_m", "must be ≥ 0 m");
        }
        if !(self.correlation_time_s > 0.0 && self.correlation_time_s.is_finite()) {
            return bad("correlation_time_s", "must be > 0 s");
        }
        if !(self.max_frequency_hz > 0.0 && self.max_frequency_hz.is_finite()) {
            return bad("max_frequency_hz", "must be > 0 Hz");
        }
        if !(0.0..=1.0).contains(&self.shear_exponent) {
            return bad("shear_exponent", "must be within 0…1 (1/7 over open land)");
        }
        if !(self.reference_altitude_m > 0.0 && self.reference_altitude_m.is_finite()) {
            return bad("reference_altitude_m", "must be > 0 m");
        }
        Ok(())
    }

    /// What the gust offsets are multiplied by at `altitude_m` above the origin: (z /
    /// z_ref)^{2α}, with z at least a metre (the power law does not hold at the ground).
    pub fn shear_factor(&self, altitude_m: f64) -> f64 {
        (altitude_m.max(1.0) / self.reference_altitude_m).powf(2.0 * self.shear_exponent)
    }
}

/// Parameters of every Wi-Wi link of a scenario (`[channel]` in the file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelConfig {
    /// Report rate of every device, Hz.
    pub rate_hz: f64,
    /// Carrier wavelength, m.
    pub wavelength_m: f64,
    /// Phase noise of an unshadowed link, rad (1σ; 0.05 rad is 2.6 mm of range).
    pub phase_noise_rad: f64,
    /// Phase noise added at full shadow, rad (1σ).
    pub shadow_phase_noise_rad: f64,
    /// RSSI at 1 m without shadowing, dBm.
    pub rssi_at_1m_dbm: f64,
    /// Path-loss exponent η (2 in free space).
    pub path_loss_exponent: f64,
    /// RSSI noise, dB (1σ).
    pub rssi_noise_db: f64,
    /// Reports below this RSSI are never received, dBm.
    pub sensitivity_dbm: f64,
    /// Radius of the sphere that stands for the UAV body, m.
    pub body_radius_m: f64,
    /// Attenuation when the body sphere blocks the line of sight, dB.
    pub body_shadow_db: f64,
    /// Width of the soft edge of the body shadow, in miss distance, m.
    pub body_shadow_edge_m: f64,
    /// Width of the soft edge of a shadow sector, °.
    pub sector_edge_deg: f64,
    /// Attenuation at which the link counts as fully shadowed for loss and phase noise, dB.
    pub full_shadow_db: f64,
    /// Loss probability of a report in the good state.
    pub loss_good: f64,
    /// Loss probability of a report in the bad state.
    pub loss_bad: f64,
    /// Long-run share of time in the bad state of an unshadowed link.
    pub bad_share_clear: f64,
    /// Long-run share of time in the bad state of a fully shadowed link.
    pub bad_share_shadowed: f64,
    /// Mean length of a bad-state burst, s.
    pub mean_burst_s: f64,
    /// Timestamp jitter of a report, ns (1σ, clipped at 3σ).
    pub timestamp_jitter_ns: f64,
    /// Constant clock offset of a device from the common clock, ns (1σ over devices).
    pub clock_offset_ns: f64,
    /// Consecutive lost reports after which a device has lost its phase lock. The paper:
    /// after packet drops "the phase values transmitted by the Wi-Wi devices become
    /// erroneous", an "incorrect phase-offset estimation". 0: never.
    pub phase_jump_after_lost: u32,
    /// Probability that a device that lost its lock comes back with a new phase offset φ₀,
    /// uniform in (−π, π]: the phase then jumps by an arbitrary amount at once.
    pub phase_jump_probability: f64,
    /// Whether the ground's reflection ripples phase and RSSI (the two-ray model,
    /// [`crate::multipath`]).
    pub ground_reflection: bool,
    /// Height of the flat ground in the scenario frame, m (0: the frame's origin is on it).
    pub ground_up_m: f64,
    /// Relative permittivity ε_r of the ground (ITU-R P.527, medium dry ground: 15).
    pub ground_permittivity: f64,
    /// Conductivity of the ground, S/m (ITU-R P.527, medium dry ground: 0.001).
    pub ground_conductivity_s_m: f64,
}

impl Default for ChannelConfig {
    fn default() -> Self {
        ChannelConfig {
            rate_hz: 20.0,
            wavelength_m: WIWI_WAVELENGTH_M,
            phase_noise_rad: 0.05,
            shadow_phase_noise_rad: 0.5,
            // −38 dBm at 1 m with η = 2.2 gives −65 dBm at the chamber's 16.67 m and −57 dBm
            // at the 7.07 m closest approach of the fly-bys, as in the paper.
            rssi_at_1m_dbm: -38.0,
            path_loss_exponent: 2.2,
            rssi_noise_db: 1.5,
            sensitivity_dbm: -95.0,
            // Centre body, battery and payload box of a 1.2 m hexacopter: it hides an antenna
            // under a rear arm from a master straight ahead.
            body_radius_m: 0.35,
            // The chamber's −65 → −85 dB drop.
            body_shadow_db: 20.0,
            body_shadow_edge_m: 0.05,
            sector_edge_deg: 3.0,
            full_shadow_db: 20.0,
            loss_good: 0.02,
            loss_bad: 0.95,
            // Loss rate 0.15·0.95 + 0.85·0.02 ≈ 16 % clear, 0.85·0.95 + 0.15·0.02 ≈ 81 %
            // shadowed: the paper's 20–80 % per device.
            bad_share_clear: 0.15,
            bad_share_shadowed: 0.85,
            mean_burst_s: 0.5,
            timestamp_jitter_ns: 200_000.0,
            clock_offset_ns: 10.0,
            // A quarter of a second without a report (at 20 Hz): at 1–2.5 m/s the range moves
            // 0.8–1.9 wavelengths meanwhile.
            phase_jump_after_lost: 5,
            // The paper: after drops the phase values "become erroneous". It does not say how
            // often; every time is the harsh reading (scenarios/README.md, "Impairments").
            phase_jump_probability: 1.0,
            // Upright dipoles over medium dry ground (scenarios/README.md, "Impairments").
            ground_reflection: true,
            ground_up_m: 0.0,
            ground_permittivity: 15.0,
            ground_conductivity_s_m: 0.001,
        }
    }
}

impl ChannelConfig {
    /// Long-run share of time in the bad state at shadow level `shadow` (0 clear … 1 full).
    pub fn bad_share(&self, shadow: f64) -> f64 {
        self.bad_share_clear + (self.bad_share_shadowed - self.bad_share_clear) * shadow.clamp(0.0, 1.0)
    }

    /// Long-run loss rate of a link held at shadow level `shadow`, ignoring sensitivity.
    pub fn expected_loss_rate(&self, shadow: f64) -> f64 {
        let bad = self.bad_share(shadow);
        bad * self.loss_bad + (1.0 - bad) * self.loss_good
    }

    /// The same channel with the long-run loss rate of an unshadowed link set to `loss`
    /// (0–1), for loss sweeps. Bursts keep their length and the good/bad loss
    /// probabilities; what changes is the share of time in bad bursts. A shadowed link never
    /// loses less than a clear one. Rates outside what the two states can make are clamped.
    pub fn with_clear_loss(&self, loss: f64) -> ChannelConfig {
        let span = (self.loss_bad - self.loss_good).max(f64::EPSILON);
        let share = ((loss - self.loss_good) / span).clamp(0.0, 1.0);
        ChannelConfig {
            bad_share_clear: share,
            bad_share_shadowed: self.bad_share_shadowed.max(share),
            ..self.clone()
        }
    }

    /// Mean RSSI without shadowing at distance `distance_m` (m), dBm.
    pub fn path_rssi_dbm(&self, distance_m: f64) -> f64 {
        self.rssi_at_1m_dbm - 10.0 * self.path_loss_exponent * distance_m.max(1e-3).log10()
    }

    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, p: &str| Err((f.to_owned(), p.to_owned()));
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("wavelength_m", self.wavelength_m),
            ("mean_burst_s", self.mean_burst_s),
            ("full_shadow_db", self.full_shadow_db),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(name, "must be a positive number");
            }
        }
        for (name, v) in [
            ("loss_good", self.loss_good),
            ("loss_bad", self.loss_bad),
            ("bad_share_clear", self.bad_share_clear),
            ("bad_share_shadowed", self.bad_share_shadowed),
            ("phase_jump_probability", self.phase_jump_probability),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, "must be a probability in 0…1");
            }
        }
        for (name, v) in [
            ("phase_noise_rad", self.phase_noise_rad),
            ("shadow_phase_noise_rad", self.shadow_phase_noise_rad),
            ("rssi_noise_db", self.rssi_noise_db),
            ("body_radius_m", self.body_radius_m),
            ("body_shadow_db", self.body_shadow_db),
            ("timestamp_jitter_ns", self.timestamp_jitter_ns),
            ("clock_offset_ns", self.clock_offset_ns),
            ("ground_conductivity_s_m", self.ground_conductivity_s_m),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, "must be ≥ 0");
            }
        }
        if !(self.ground_permittivity >= 1.0 && self.ground_permittivity.is_finite()) {
            return bad("ground_permittivity", "must be ≥ 1 (the vacuum's)");
        }
        if !self.ground_up_m.is_finite() {
            return bad("ground_up_m", "must be a number of metres");
        }
        if self.timestamp_jitter_ns * 3.0 >= 0.5e9 / self.rate_hz {
            return bad("timestamp_jitter_ns", "must stay below a sixth of the report period");
        }
        Ok(())
    }
}

/// A body-frame direction range in which an arm or a propeller shadows an antenna.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadowSector {
    /// Centre of the sector, ° counter-clockwise from the body's forward axis, seen from above.
    pub azimuth_deg: f64,
    /// Full width of the sector, °.
    pub width_deg: f64,
    /// Attenuation inside the sector, dB.
    pub depth_db: f64,
}

/// The error model and rate of one kind of satellite fix. A table in a scenario file replaces
/// the whole model, so it must give every field.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixNoise {
    /// Fixes per second, Hz; 0 disables the sensor.
    pub rate_hz: f64,
    /// Standard deviation of the slow bias, east and north each, m.
    pub horizontal_bias_m: f64,
    /// Standard deviation of the slow bias, up, m.
    pub vertical_bias_m: f64,
    /// Correlation time of the bias, s.
    pub bias_time_s: f64,
    /// White noise per fix, east and north each, m (1σ).
    pub horizontal_noise_m: f64,
    /// White noise per fix, up, m (1σ).
    pub vertical_noise_m: f64,
}

impl FixNoise {
    /// A single-frequency GNSS receiver: 5 Hz, metres of wander.
    pub fn gnss() -> FixNoise {
        FixNoise {
            rate_hz: 5.0,
            horizontal_bias_m: 1.5,
            vertical_bias_m: 3.0,
            bias_time_s: 60.0,
            horizontal_noise_m: 0.3,
            vertical_noise_m: 0.6,
        }
    }

    /// An RTK-GNSS receiver with a fixed solution: 10 Hz, centimetres.
    pub fn rtk() -> FixNoise {
        FixNoise {
            rate_hz: 10.0,
            horizontal_bias_m: 0.01,
            vertical_bias_m: 0.02,
            bias_time_s: 10.0,
            horizontal_noise_m: 0.01,
            vertical_noise_m: 0.02,
        }
    }

    fn check(&self) -> Result<(), (String, String)> {
        let values = [
            ("rate_hz", self.rate_hz),
            ("horizontal_bias_m", self.horizontal_bias_m),
            ("vertical_bias_m", self.vertical_bias_m),
            ("horizontal_noise_m", self.horizontal_noise_m),
            ("vertical_noise_m", self.vertical_noise_m),
        ];
        if let Some((name, _)) = values.iter().find(|(_, v)| !(*v >= 0.0 && v.is_finite())) {
            return Err(((*name).to_owned(), "must be ≥ 0".to_owned()));
        }
        if !(self.bias_time_s > 0.0 && self.bias_time_s.is_finite()) {
            return Err(("bias_time_s".to_owned(), "must be > 0 s".to_owned()));
        }
        Ok(())
    }
}

/// Every position sensor of a scenario (`[sensors]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// Rate of the `pose` records, Hz.
    pub pose_rate_hz: f64,
    /// White noise of the pose velocity, per axis, m/s (1σ).
    pub velocity_noise_m_s: f64,
    /// Slow error of the pose velocity while the pose is plain GNSS, per axis, m/s (1σ): a
    /// Doppler velocity's multipath and atmosphere part, which no RTK position ties down.
    /// Integrated over a 40 s approach, 3 cm/s is a metre. On RTK the autopilot's filter
    /// holds its velocity to its centimetre positions, so RTK poses get the white part only.
    pub gnss_velocity_bias_m_s: f64,
    /// Correlation time of that slow error, s.
    pub gnss_velocity_bias_time_s: f64,
    /// Error of the pose's roll and pitch, each, ° (1σ): an autopilot's attitude, held to
    /// gravity by its accelerometers.
    pub attitude_tilt_deg: f64,
    /// Error of the pose's heading, ° (1σ): from a magnetometer beside motors and batteries,
    /// the autopilot's most fragile output.
    pub attitude_heading_deg: f64,
    /// Correlation time of the attitude errors, s.
    pub attitude_error_time_s: f64,
    pub gnss: FixNoise,
    pub rtk: FixNoise,
    /// Spans in which UAVs lose their RTK fix (`[[sensors.rtk_outage]]`, none by default).
    #[serde(rename = "rtk_outage")]
    pub rtk_outages: Vec<RtkOutage>,
}

/// A span without RTK: the RTK receiver reports nothing, and the pose (the autopilot's
/// solution) is the plain GNSS one, metres off and slowly wandering (the `gnss` receiver's
/// error, its bias included), with `fix = gnss`. The switch is at once: no EKF spreads the
/// jump over seconds, the harder case. `{ from_s = 0 }` flies on plain GNSS only.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtkOutage {
    /// The UAVs that lose RTK; none named: every UAV.
    #[serde(default)]
    pub uavs: Vec<UavId>,
    /// Scenario time the fix is lost, s.
    pub from_s: f64,
    /// Scenario time it is back, s; absent: not before the run ends.
    #[serde(default)]
    pub until_s: Option<f64>,
}

impl RtkOutage {
    /// Whether this outage hits `uav`.
    pub fn hits(&self, uav: &UavId) -> bool {
        self.uavs.is_empty() || self.uavs.contains(uav)
    }

    /// Whether the outage lasts at scenario time `t_s` (s), for the UAVs it [`hits`](Self::hits).
    pub fn spans(&self, t_s: f64) -> bool {
        t_s >= self.from_s && self.until_s.is_none_or(|until| t_s < until)
    }
}

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsConfig {
            pose_rate_hz: 20.0,
            velocity_noise_m_s: 0.02,
            // Single-frequency receivers state 0.05 m/s of velocity accuracy (u-blox M8 and
            // M9 data sheets); the slow part taken as 3 cm/s per axis, 30 s correlated.
            gnss_velocity_bias_m_s: 0.03,
            gnss_velocity_bias_time_s: 30.0,
            // Harsh readings of a MEMS autopilot in flight (scenarios/README.md,
            // "Impairments"): tenths of a degree of tilt, degrees of heading, slowly varying.
            attitude_tilt_deg: 0.5,
            attitude_heading_deg: 2.0,
            attitude_error_time_s: 20.0,
            gnss: FixNoise::gnss(),
            rtk: FixNoise::rtk(),
            rtk_outages: Vec::new(),
        }
    }
}

impl SensorsConfig {
    pub(crate) fn check(&self) -> Result<(), (String, String)> {
        if !(self.pose_rate_hz > 0.0 && self.pose_rate_hz.is_finite()) {
            return Err(("pose_rate_hz".into(), "must be > 0 Hz".into()));
        }
        if !(self.velocity_noise_m_s >= 0.0 && self.velocity_noise_m_s.is_finite()) {
            return Err(("velocity_noise_m_s".into(), "must be ≥ 0 m/s".into()));
        }
        if !(self.gnss_velocity_bias_m_s >= 0.0 && self.gnss_velocity_bias_m_s.is_finite()) {
            return Err(("gnss_velocity_bias_m_s".into(), "must be ≥ 0 m/s".into()));
        }
        if !(self.gnss_velocity_bias_time_s > 0.0 && self.gnss_velocity_bias_time_s.is_finite()) {
            return Err(("gnss_velocity_bias_time_s".into(), "must be > 0 s".into()));
        }
        for (name, v) in [
            ("attitude_tilt_deg", self.attitude_tilt_deg),
            ("attitude_heading_deg", self.attitude_heading_deg),
        ] {
            if !(0.0..=30.0).contains(&v) {
                return Err((name.into(), "must be within 0…30°".into()));
            }
        }
        if !(self.attitude_error_time_s > 0.0 && self.attitude_error_time_s.is_finite()) {
            return Err(("attitude_error_time_s".into(), "must be > 0 s".into()));
        }
        self.gnss.check().map_err(|(f, p)| (format!("gnss.{f}"), p))?;
        self.rtk.check().map_err(|(f, p)| (format!("rtk.{f}"), p))?;
        for (i, outage) in self.rtk_outages.iter().enumerate() {
            let field = |name: &str| format!("rtk_outage[{i}].{name}");
            if !(outage.from_s >= 0.0 && outage.from_s.is_finite()) {
                return Err((field("from_s"), "must be ≥ 0 s".into()));
            }
            if outage.until_s.is_some_and(|until| !(until > outage.from_s && until.is_finite())) {
                return Err((field("until_s"), "must be after from_s".into()));
            }
        }
        Ok(())
    }
}
