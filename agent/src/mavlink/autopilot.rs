//! The agent's side of one autopilot link, sans I/O.
//!
//! [`Autopilot`] takes the bytes the link delivers (`handle_bytes`, and `end_datagram` after
//! each UDP datagram), hands out poses on the common clock from [`Autopilot::poll_pose`], and
//! the frames to send from [`Autopilot::poll_transmit`]: a HEARTBEAT every second (routers
//! and autopilots learn the agent from it), a TIMESYNC request every `timesync_interval_ns`,
//! answers to the autopilot's own TIMESYNC requests, a MAV_CMD_SET_MESSAGE_INTERVAL for each
//! message the pose needs that has not arrived for two seconds (ArduPilot streams ATTITUDE,
//! not ATTITUDE_QUATERNION, unless asked), and — only when sending guidance is
//! enabled — one SET_POSITION_TARGET_LOCAL_NED per [`Guidance`] handed to
//! [`Autopilot::handle_guidance`]. Call [`Autopilot::handle_timeout`] at
//! [`Autopilot::poll_timeout`].
//!
//! A pose is made for each position message (GLOBAL_POSITION_INT, or LOCAL_POSITION_NED in
//! the local mode) of the configured autopilot, with its latest attitude and GNSS fix type,
//! once its boot clock is placed on the common clock. Frames of other systems or components
//! (a ground station, a camera) are counted and ignored.

use std::collections::VecDeque;

use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType,
    SYSTEM_TIME_DATA, TIMESYNC_DATA,
};
use mavlink::{MavHeader, Message as _, MessageData};
use ultraspot_protocol::time::NANOS_PER_MILLI;
use ultraspot_protocol::{CommonTime, Enu, FixKind, Geodetic, Guidance, Pose, Quaternion, UavId};

use super::boot_clock::BootClock;
use super::convert;
use super::frame::{FrameCounters, Framer, Signing};

/// Where poses take their position from.
#[derive(Debug, Clone, PartialEq)]
pub enum PositionSource {
    /// GLOBAL_POSITION_INT, placed in ENU from `origin`, or from the first fix when `None`.
    Global { origin: Option<Geodetic> },
    /// LOCAL_POSITION_NED, whose origin is at this point of the swarm's ENU frame, m.
    Local { origin: Enu },
}

/// How the link behaves; ids as MAVLink numbers them.
#[derive(Debug, Clone)]
pub struct AutopilotConfig {
    /// The UAV the poses are of.
    pub uav: UavId,
    /// The vehicle's MAVLink system id; the agent uses it too, as companion computers do.
    pub system_id: u8,
    /// The autopilot's component id (1: MAV_COMP_ID_AUTOPILOT1).
    pub autopilot_component: u8,
    /// The agent's component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    pub position: PositionSource,
    /// MAVLink 2 signing: with it, only frames signed with its key are accepted and every
    /// frame sent is signed.
    pub signing: Option<Signing>,
    /// Between TIMESYNC requests, ns.
    pub timesync_interval_ns: i64,
    /// Send guidance as setpoints; off unless the configuration asks for it.
    pub send_guidance: bool,
}

/// An attitude older than this against the position it would go with is not used, ns.
const ATTITUDE_MAX_AGE_MS: u32 = 500;
const HEARTBEAT_INTERVAL_NS: i64 = 1_000 * NANOS_PER_MILLI;
/// A needed message silent this long is asked for again, ns.
const STREAM_SILENCE_NS: i64 = 2_000 * NANOS_PER_MILLI;

/// What the link did, beyond the framer's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AutopilotCounters {
    pub frames: FrameCounters,
    /// Poses made.
    pub poses: u64,
    /// Position messages dropped: no boot-clock mapping yet, or no recent attitude.
    pub poses_waiting: u64,
    /// Frames of other systems or components.
    pub other_sources: u64,
    /// Setpoints queued for the autopilot.
    pub setpoints: u64,
    /// MAV_CMD_SET_MESSAGE_INTERVAL requests for silent streams.
    pub stream_requests: u64,
    /// Autopilot reboots seen (boot time ran backwards).
    pub reboots: u64,
}

/// One autopilot link's state.
pub struct Autopilot {
    config: AutopilotConfig,
    framer: Framer,
    boot: BootClock,
    origin: Option<Geodetic>,
    /// Latest attitude, FLU → ENU, and its boot time, ms.
    attitude: Option<(u32, Quaternion)>,
    fix: FixKind,
    last_pose: Option<Pose>,
    poses: VecDeque<Pose>,
    transmits: VecDeque<Vec<u8>>,
    sequence: u8,
    next_heartbeat: CommonTime,
    next_timesync: CommonTime,
    /// The messages a pose needs, the rate to ask for, Hz, and when each last arrived.
    streams: [(u32, f32, Option<CommonTime>); 4],
    counters: AutopilotCounters,
}

impl Autopilot {
    pub fn new(mut config: AutopilotConfig, now: CommonTime) -> Autopilot {
        let origin = match &config.position {
            PositionSource::Global { origin } => *origin,
            PositionSource::Local { .. } => None,
        };
        let framer = Framer::new(config.signing.take());
        let position_id = match config.position {
            PositionSource::Global { .. } => GLOBAL_POSITION_INT_DATA::ID,
            PositionSource::Local { .. } => LOCAL_POSITION_NED_DATA::ID,
        };
        let streams = [
            (ATTITUDE_QUATERNION_DATA::ID, 50.0, None),
            (position_id, 20.0, None),
            (GPS_RAW_INT_DATA::ID, 5.0, None),
            (SYSTEM_TIME_DATA::ID, 1.0, None),
        ];
        Autopilot {
            config,
            framer,
            boot: BootClock::default(),
            origin,
            attitude: None,
            fix: FixKind::None,
            last_pose: None,
            poses: VecDeque::new(),
            transmits: VecDeque::new(),
            sequence: 0,
            next_heartbeat: now,
            next_timesync: now,
            streams,
            counters: AutopilotCounters::default(),
        }
    }

    pub fn counters(&self) -> AutopilotCounters {
        AutopilotCounters { frames: self.framer.counters(), reboots: self.boot.reboots(), ..self.counters }
    }

    /// Whether guidance goes out as setpoints on a link without signing (which the
    /// configuration allows only with `mavlink.allow_unsigned_setpoints`).
    pub fn sends_unsigned_setpoints(&self) -> bool {
        self.config.send_guidance && !self.framer.signs()
    }

    /// The geodetic origin of the ENU frame, once configured or taken from the first fix.
    pub fn origin(&self) -> Option<Geodetic> {
        self.origin
    }

    /// Bytes from the link, received at `now`.
    pub fn handle_bytes(&mut self, bytes: &[u8], now: CommonTime) {
        self.framer.push(bytes);
        while let Some(frame) = self.framer.next_frame(now) {
            let from_autopilot = frame.header.system_id == u32::from(self.config.system_id)
                && frame.header.component_id == self.config.autopilot_component;
            if from_autopilot {
                self.handle_message(&frame.message, now);
            } else {
                self.counters.other_sources += 1;
            }
        }
    }

    /// The datagram whose bytes were just handled has ended.
    pub fn end_datagram(&mut self) {
        self.framer.end_datagram();
    }

    fn handle_message(&mut self, message: &MavMessage, now: CommonTime) {
        let id = message.message_id();
        if let Some(stream) = self.streams.iter_mut().find(|(s, _, _)| *s == id) {
            stream.2 = Some(now);
        }
        match message {
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                // The autopilot's own request: answer with the common time.
                let answer = TIMESYNC_DATA { tc1: now.0, ts1: t.ts1 };
                self.queue(&MavMessage::TIMESYNC(answer), now);
            }
            MavMessage::TIMESYNC(t) => {
                self.boot.handle_timesync_answer(t.tc1, t.ts1, now);
            }
            MavMessage::SYSTEM_TIME(t) => self.boot.handle_system_time(t.time_unix_usec, t.time_boot_ms),
            MavMessage::GPS_RAW_INT(g) => self.fix = convert::fix_kind(g.fix_type),
            MavMessage::ATTITUDE_QUATERNION(a) => {
                self.boot.observe_boot(a.time_boot_ms);
                if let Some(q) = convert::attitude(a) {
                    self.attitude = Some((a.time_boot_ms, q));
                }
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                if let PositionSource::Global { .. } = self.config.position {
                    let origin = *self.origin.get_or_insert_with(|| convert::global_geodetic(g));
                    let (position, velocity) = convert::global_position(g, &origin);
                    self.make_pose(g.time_boot_ms, position, velocity);
                }
            }
            MavMessage::LOCAL_POSITION_NED(l) => {
                if let PositionSource::Local { origin } = self.config.position {
                    let (position, velocity) = convert::local_position(l, &origin);
                    self.make_pose(l.time_boot_ms, position, velocity);
                }
            }
            _ => {}
        }
    }

    fn make_pose(&mut self, boot_ms: u32, position: Enu, velocity: Enu) {
        self.boot.observe_boot(boot_ms);
        let attitude = self.attitude.filter(|(at, _)| boot_ms.abs_diff(*at) <= ATTITUDE_MAX_AGE_MS);
        let (Some(time), Some((_, orientation))) = (self.boot.to_common(boot_ms), attitude) else {
            self.counters.poses_waiting += 1;
            return;
        };
        if !(position.is_finite() && velocity.is_finite()) {
            self.counters.poses_waiting += 1;
            return;
        }
        let pose =
            Pose { uav: self.config.uav.clone(), time, position, orientation, velocity, fix: self.fix };
        self.counters.poses += 1;
        self.last_pose = Some(pose.clone());
        self.poses.push_back(pose);
    }

    /// The next pose made from the autopilot's frames.
    #[must_use]
    pub fn poll_pose(&mut self) -> Option<Pose> {
        self.poses.pop_front()
    }

    /// New guidance: sent as a setpoint when guidance is enabled and a pose and the boot
    /// clock are known (the setpoint follows the current track and heading).
    pub fn handle_guidance(&mut self, guidance: &Guidance, now: CommonTime) {
        if !self.config.send_guidance {
            return;
        }
        let (Some(pose), Some(boot_ms)) = (&self.last_pose, self.boot.to_boot_ms(now)) else { return };
        let setpoint = convert::setpoint(
            guidance,
            pose,
            boot_ms,
            self.config.system_id,
            self.config.autopilot_component,
        );
        self.counters.setpoints += 1;
        self.queue(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(setpoint), now);
    }

    /// Sends what is due at `now`: heartbeat, TIMESYNC request.
    pub fn handle_timeout(&mut self, now: CommonTime) {
        if now >= self.next_heartbeat {
            let heartbeat = HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            };
            self.queue(&MavMessage::HEARTBEAT(heartbeat), now);
            self.next_heartbeat = now.saturating_add_nanos(HEARTBEAT_INTERVAL_NS);
            self.request_silent_streams(now);
        }
        if now >= self.next_timesync {
            let request = TIMESYNC_DATA { tc1: 0, ts1: self.boot.request(now) };
            self.queue(&MavMessage::TIMESYNC(request), now);
            self.next_timesync = now.saturating_add_nanos(self.config.timesync_interval_ns);
        }
    }

    /// Asks the autopilot for each needed message that has not arrived lately.
    fn request_silent_streams(&mut self, now: CommonTime) {
        let silent: Vec<(u32, f32)> = self
            .streams
            .iter()
            .filter(|(_, _, seen)| seen.is_none_or(|t| now.nanos_since(t) > STREAM_SILENCE_NS))
            .map(|&(id, hz, _)| (id, hz))
            .collect();
        for (id, hz) in silent {
            let command = COMMAND_LONG_DATA {
                param1: id as f32,
                // The interval, µs.
                param2: 1e6 / hz,
                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                target_system: self.config.system_id,
                target_component: self.config.autopilot_component,
                ..COMMAND_LONG_DATA::DEFAULT
            };
            self.counters.stream_requests += 1;
            self.queue(&MavMessage::COMMAND_LONG(command), now);
        }
    }

    /// When [`Autopilot::handle_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> CommonTime {
        self.next_heartbeat.min(self.next_timesync)
    }

    /// The next frame to send.
    #[must_use]
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.transmits.pop_front()
    }

    fn queue(&mut self, message: &MavMessage, now: CommonTime) {
        let header = MavHeader {
            system_id: u32::from(self.config.system_id),
            component_id: self.config.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.transmits.push_back(self.framer.encode(header, message, now));
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use mavlink::dialects::common::{
        ATTITUDE_QUATERNION_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, GpsFixType, SYSTEM_TIME_DATA,
    };
    use ultraspot_protocol::{SpotId, SpotRef};

    use super::*;

    const MS: i64 = NANOS_PER_MILLI;
    /// The autopilot booted at this common time (2026-01-01T00:00:00Z).
    const BOOT: i64 = 1_767_225_600_000_000_000;

    fn config(send_guidance: bool) -> AutopilotConfig {
        AutopilotConfig {
            uav: UavId::new("b").unwrap(),
            system_id: 1,
            autopilot_component: 1,
            component_id: 191,
            position: PositionSource::Global { origin: None },
            signing: None,
            timesync_interval_ns: 1_000 * MS,
            send_guidance,
        }
    }

    /// Frames as the autopilot (system 1, component 1) or another source would send them.
    fn from(system_id: u8, component_id: u8, message: MavMessage) -> Vec<u8> {
        let header = MavHeader { system_id: u32::from(system_id), component_id, sequence: 0 };
        Framer::new(None).encode(header, &message, CommonTime(BOOT))
    }

    fn decode_all(bytes: &[Vec<u8>]) -> Vec<MavMessage> {
        let mut framer = Framer::new(None);
        bytes.iter().for_each(|b| framer.push(b));
        std::iter::from_fn(|| framer.next_frame(CommonTime(BOOT))).map(|f| f.message).collect()
    }

    fn position(boot_ms: u32, lat: i32) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: boot_ms,
            lat,
            lon: 1_390_000_000,
            alt: 50_000,
            relative_alt: 0,
            vx: 100,
            vy: 0,
            vz: 0,
            hdg: 0,
        })
    }

    fn level_facing_north(boot_ms: u32) -> MavMessage {
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: boot_ms,
            q1: 1.0,
            ..ATTITUDE_QUATERNION_DATA::DEFAULT
        })
    }

    fn system_time(boot_ms: u32) -> MavMessage {
        let unix_us = (BOOT / 1_000) as u64 + u64::from(boot_ms) * 1_000;
        MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: unix_us, time_boot_ms: boot_ms })
    }

    #[test]
    fn poses_wait_for_the_clock_and_an_attitude_then_carry_both() {
        let mut ap = Autopilot::new(config(false), CommonTime(BOOT));
        let now = CommonTime(BOOT + 10_000 * MS);
        ap.handle_bytes(&from(1, 1, position(10_000, 350_000_000)), now);
        ap.handle_bytes(&from(1, 1, system_time(10_000)), now);
        ap.handle_bytes(&from(1, 1, position(10_000, 350_000_000)), now);
        ap.handle_bytes(&from(1, 1, level_facing_north(10_010)), now);
        let fix =
            GPS_RAW_INT_DATA { fix_type: GpsFixType::GPS_FIX_TYPE_RTK_FIXED, ..GPS_RAW_INT_DATA::DEFAULT };
        ap.handle_bytes(&from(1, 1, MavMessage::GPS_RAW_INT(fix)), now);
        // 1e-5° north of the first fix, the origin: 1.111951 m.
        ap.handle_bytes(&from(1, 1, position(10_050, 350_000_100)), now);
        assert_eq!(ap.counters().poses_waiting, 2);
        let pose = ap.poll_pose().expect("a pose");
        assert_eq!(ap.poll_pose(), None);
        assert_eq!(pose.time, CommonTime(BOOT + 10_050 * MS));
        assert!((pose.position.north - 1.111951).abs() < 1e-6, "{:?}", pose.position);
        assert!((pose.velocity.north - 1.0).abs() < 1e-12);
        assert!((pose.orientation.yaw() - FRAC_PI_2).abs() < 1e-9);
        assert_eq!(pose.fix, FixKind::Rtk);
        assert_eq!(ap.origin().map(|o| o.lat_deg), Some(35.0));
    }

    #[test]
    fn other_systems_and_components_are_ignored() {
        let mut ap = Autopilot::new(config(false), CommonTime(BOOT));
        let now = CommonTime(BOOT + 10_000 * MS);
        ap.handle_bytes(&from(255, 190, system_time(10_000)), now);
        ap.handle_bytes(&from(1, 100, level_facing_north(10_000)), now);
        ap.handle_bytes(&from(1, 1, position(10_000, 350_000_000)), now);
        assert_eq!(ap.poll_pose(), None);
        assert_eq!((ap.counters().other_sources, ap.counters().poses_waiting), (2, 1));
    }

    #[test]
    fn heartbeat_and_timesync_go_out_on_their_timers_and_requests_are_answered() {
        let mut ap = Autopilot::new(config(false), CommonTime(BOOT));
        ap.handle_timeout(CommonTime(BOOT));
        assert_eq!(ap.poll_timeout(), CommonTime(BOOT + 1_000 * MS));
        let request = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: 77 });
        ap.handle_bytes(&from(1, 1, request), CommonTime(BOOT + 5));
        let sent: Vec<Vec<u8>> = std::iter::from_fn(|| ap.poll_transmit()).collect();
        // Stream requests have a test of their own.
        let messages: Vec<MavMessage> =
            decode_all(&sent).into_iter().filter(|m| !matches!(m, MavMessage::COMMAND_LONG(_))).collect();
        assert!(matches!(messages[0], MavMessage::HEARTBEAT(_)), "{messages:?}");
        assert_eq!(messages[1], MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: BOOT }));
        assert_eq!(messages[2], MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: BOOT + 5, ts1: 77 }));
        // The autopilot answers the request 2 ms later from its boot clock at 4 000 ms: the
        // round trip is centred on boot time 4 000 ms = common BOOT + 1 ms.
        let answer = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 4_000 * MS, ts1: BOOT });
        ap.handle_bytes(&from(1, 1, answer), CommonTime(BOOT + 2 * MS));
        ap.handle_bytes(&from(1, 1, level_facing_north(4_100)), CommonTime(BOOT));
        ap.handle_bytes(&from(1, 1, position(4_100, 350_000_000)), CommonTime(BOOT));
        assert_eq!(ap.poll_pose().map(|p| p.time), Some(CommonTime(BOOT - 3_999 * MS + 4_100 * MS)));
    }

    #[test]
    fn silent_streams_are_asked_for_and_arriving_ones_are_not() {
        let mut ap = Autopilot::new(config(false), CommonTime(BOOT));
        ap.handle_bytes(&from(1, 1, level_facing_north(0)), CommonTime(BOOT));
        ap.handle_bytes(&from(1, 1, system_time(0)), CommonTime(BOOT));
        ap.handle_timeout(CommonTime(BOOT + 1_000 * MS));
        let sent: Vec<Vec<u8>> = std::iter::from_fn(|| ap.poll_transmit()).collect();
        let asked: Vec<(f32, f32)> = decode_all(&sent)
            .into_iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                    Some((c.param1, c.param2))
                }
                _ => None,
            })
            .collect();
        // GLOBAL_POSITION_INT (33) at 20 Hz, GPS_RAW_INT (24) at 5 Hz: intervals in µs.
        assert_eq!(asked, vec![(33.0, 50_000.0), (24.0, 200_000.0)]);
        // Three seconds on, the attitude and the clock have gone silent too.
        ap.handle_timeout(CommonTime(BOOT + 3_001 * MS));
        assert_eq!(ap.counters().stream_requests, 2 + 4);
    }

    fn guidance() -> Guidance {
        Guidance {
            uav: UavId::new("b").unwrap(),
            spot: SpotRef { owner: UavId::new("a").unwrap(), spot: SpotId::new("s1").unwrap() },
            time: CommonTime(BOOT + 10_100 * MS),
            heading_correction_rad: 0.0,
            approach_speed_m_s: 0.5,
            distance_m: 10.0,
            abort: false,
        }
    }

    #[test]
    fn guidance_becomes_a_setpoint_only_when_enabled() {
        for enabled in [false, true] {
            let mut ap = Autopilot::new(config(enabled), CommonTime(BOOT));
            let now = CommonTime(BOOT + 10_100 * MS);
            ap.handle_bytes(&from(1, 1, system_time(10_000)), now);
            ap.handle_bytes(&from(1, 1, level_facing_north(10_000)), now);
            ap.handle_bytes(&from(1, 1, position(10_000, 350_000_000)), now);
            ap.handle_guidance(&guidance(), now);
            let sent: Vec<Vec<u8>> = std::iter::from_fn(|| ap.poll_transmit()).collect();
            let setpoints: Vec<_> = decode_all(&sent)
                .into_iter()
                .filter_map(|m| match m {
                    MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => Some(s),
                    _ => None,
                })
                .collect();
            if enabled {
                // Flying north at 1 m/s: 0.5 m/s north, stamped 10 100 ms on the boot clock.
                assert_eq!(setpoints.len(), 1);
                assert_eq!((setpoints[0].vx, setpoints[0].vy, setpoints[0].time_boot_ms), (0.5, 0.0, 10_100));
            } else {
                assert!(setpoints.is_empty());
            }
        }
    }
}
