//! proptest strategies for every message: valid values only, so that any round-trip failure is
//! a codec bug and not a generator artefact.
#![allow(dead_code)] // each test file uses a different subset

use std::f64::consts::PI;

use proptest::prelude::*;
use ultraspot_protocol::*;

pub fn id_string() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_.-]{1,16}"
}

pub fn uav() -> impl Strategy<Value = UavId> {
    id_string().prop_map(|s| UavId::new(s).unwrap())
}

pub fn spot_id() -> impl Strategy<Value = SpotId> {
    id_string().prop_map(|s| SpotId::new(s).unwrap())
}

pub fn device() -> impl Strategy<Value = DeviceId> {
    id_string().prop_map(|s| DeviceId::new(s).unwrap())
}

pub fn schedule_id() -> impl Strategy<Value = ScheduleId> {
    id_string().prop_map(|s| ScheduleId::new(s).unwrap())
}

pub fn time() -> impl Strategy<Value = CommonTime> {
    (0..i64::MAX / 2).prop_map(CommonTime)
}

/// Two ordered instants.
pub fn interval() -> impl Strategy<Value = (CommonTime, CommonTime)> {
    (0..i64::MAX / 4, 0..i64::MAX / 4).prop_map(|(a, len)| (CommonTime(a), CommonTime(a + len)))
}

pub fn metres() -> impl Strategy<Value = f64> {
    -1.0e5..1.0e5
}

pub fn enu() -> impl Strategy<Value = Enu> {
    (metres(), metres(), metres()).prop_map(|(e, n, u)| Enu::new(e, n, u))
}

pub fn quaternion() -> impl Strategy<Value = Quaternion> {
    (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, 0.1f64..1.0).prop_map(|(x, y, z, w)| {
        let n = (w * w + x * x + y * y + z * z).sqrt();
        Quaternion { w: w / n, x: x / n, y: y / n, z: z / n }
    })
}

pub fn fix() -> impl Strategy<Value = FixKind> {
    prop_oneof![Just(FixKind::None), Just(FixKind::Gnss), Just(FixKind::Rtk)]
}

pub fn spot_ref() -> impl Strategy<Value = SpotRef> {
    (uav(), spot_id()).prop_map(|(owner, spot)| SpotRef { owner, spot })
}

pub fn pose() -> impl Strategy<Value = Pose> {
    (uav(), time(), enu(), quaternion(), enu(), fix()).prop_map(
        |(uav, time, position, orientation, velocity, fix)| Pose {
            uav,
            time,
            position,
            orientation,
            velocity,
            fix,
        },
    )
}

pub fn wiwi() -> impl Strategy<Value = WiWiSample> {
    (uav(), device(), uav(), any::<u32>(), time(), -PI + 1e-12..=PI, -130.0f64..=0.0).prop_map(
        |(uav, device, peer, seq, time, phase_rad, rssi_dbm)| WiWiSample {
            uav,
            device,
            peer,
            seq,
            time,
            phase_rad,
            rssi_dbm,
        },
    )
}

pub fn spot() -> impl Strategy<Value = SpotAnnouncement> {
    (
        uav(),
        spot_id(),
        any::<u32>(),
        enu(),
        (1.0f64..100.0, 0.01f64..50.0, 0.01f64..50.0),
        interval(),
        any::<bool>(),
        proptest::option::of(mount_enu()),
    )
        .prop_map(
            |(
                owner,
                spot,
                epoch,
                beam_origin,
                (range, half_width_m, half_depth_m),
                (from, until),
                withdrawn,
                transmitter_offset,
            )| {
                SpotAnnouncement {
                    owner,
                    spot,
                    epoch,
                    centre: beam_origin.add(&Enu::new(0.0, 0.0, -range)),
                    beam_origin,
                    half_width_m,
                    half_depth_m,
                    valid_from: from,
                    valid_until: until,
                    withdrawn,
                    transmitter_offset,
                }
            },
        )
}

/// A radio's offset from a body centre, m: within the 10 m every decoder allows.
pub fn mount_m() -> impl Strategy<Value = f64> {
    -10.0f64..=10.0
}

pub fn mount_enu() -> impl Strategy<Value = Enu> {
    (mount_m(), mount_m(), mount_m()).prop_map(|(e, n, u)| Enu::new(e, n, u))
}

pub fn mount_body() -> impl Strategy<Value = BodyVector> {
    (mount_m(), mount_m(), mount_m()).prop_map(|(f, l, u)| BodyVector::new(f, l, u))
}

pub fn devices() -> impl Strategy<Value = Devices> {
    let slave = (device(), uav(), mount_body()).prop_map(|(device, peer, offset)| SlaveDevice {
        device,
        peer,
        offset,
    });
    (uav(), proptest::option::of(mount_body()), proptest::collection::vec(slave, 0..8))
        .prop_map(|(uav, master, slaves)| Devices { uav, master, slaves })
}

pub fn method() -> impl Strategy<Value = EstimateMethod> {
    prop_oneof![
        Just(EstimateMethod::PaperHovering),
        Just(EstimateMethod::PaperCounterDirectional),
        Just(EstimateMethod::Fusion),
        Just(EstimateMethod::Rtk),
        Just(EstimateMethod::Gnss),
        Just(EstimateMethod::Route),
    ]
}

pub fn estimate() -> impl Strategy<Value = Estimate> {
    (uav(), spot_ref(), method(), time(), interval(), 0..i64::MAX, 0..i64::MAX, 0.0f64..1.0e5).prop_map(
        |(uav, spot, method, time, (entry_time, exit_time), entry_sigma_ns, exit_sigma_ns, distance_m)| {
            Estimate {
                uav,
                spot,
                method,
                time,
                entry_time,
                exit_time,
                entry_sigma_ns,
                exit_sigma_ns,
                distance_m,
            }
        },
    )
}

pub fn plan() -> impl Strategy<Value = Plan> {
    let status =
        prop_oneof![Just(PlanStatus::Ranked), Just(PlanStatus::Negotiating), Just(PlanStatus::Committed)];
    // The window, when there is one, is for the entry's own spot (the decoder checks it).
    let entry = (spot_ref(), interval(), status, proptest::option::of(window())).prop_map(
        |(spot, (entry_time, exit_time), status, window)| {
            let window = window.map(|w| Window { spot: spot.clone(), ..w });
            PlanEntry { spot, entry_time, exit_time, status, window }
        },
    );
    (uav(), time(), proptest::collection::vec(entry, 0..8)).prop_map(|(uav, time, entries)| Plan {
        uav,
        time,
        entries,
    })
}

pub fn window() -> impl Strategy<Value = Window> {
    (schedule_id(), uav(), spot_ref(), any::<u32>(), interval(), 0..=messages::MAX_GUARD_NS, time()).prop_map(
        |(schedule, visitor, spot, epoch, (on_time, off_time), guard_ns, commit_deadline)| Window {
            schedule,
            visitor,
            spot,
            epoch,
            on_time,
            off_time,
            guard_ns,
            commit_deadline,
        },
    )
}

pub fn step() -> impl Strategy<Value = ScheduleStep> {
    (schedule_id(), uav(), any::<u32>()).prop_map(|(schedule, visitor, epoch)| ScheduleStep {
        schedule,
        visitor,
        epoch,
    })
}

pub fn abort_reason() -> impl Strategy<Value = AbortReason> {
    prop_oneof![
        Just(AbortReason::SpotMissed),
        Just(AbortReason::Shutdown),
        Just(AbortReason::PeerLost),
        Just(AbortReason::ClockUncertain),
        "[ -~]{0,40}".prop_map(AbortReason::Other),
    ]
}

pub fn request() -> impl Strategy<Value = ScheduleRequest> {
    prop_oneof![
        window().prop_map(ScheduleRequest::Propose),
        window().prop_map(ScheduleRequest::Revise),
        step().prop_map(ScheduleRequest::Commit),
        (step(), abort_reason()).prop_map(|(step, reason)| ScheduleRequest::Abort { step, reason }),
        (window(), 0.0..=MAX_PASS_BITS).prop_map(|(window, expected_bits)| ScheduleRequest::Bid {
            window,
            value: PassValue { expected_bits }
        }),
    ]
}

pub fn reject_reason() -> impl Strategy<Value = RejectReason> {
    prop_oneof![
        schedule_id().prop_map(|other| RejectReason::Overlap { other }),
        Just(RejectReason::UnknownSpot),
        Just(RejectReason::SpotUnavailable),
        any::<u32>().prop_map(|current| RejectReason::StaleEpoch { current }),
        Just(RejectReason::DeadlinePassed),
        Just(RejectReason::UnknownSchedule),
        Just(RejectReason::ClockUncertain),
        Just(RejectReason::InvalidWindow),
        any::<u32>().prop_map(|limit| RejectReason::TooManySchedules { limit }),
    ]
}

pub fn reply() -> impl Strategy<Value = ScheduleReply> {
    prop_oneof![
        step().prop_map(ScheduleReply::Accepted),
        (step(), reject_reason()).prop_map(|(step, reason)| ScheduleReply::Rejected { step, reason }),
        window().prop_map(ScheduleReply::Counter),
        (step(), time()).prop_map(|(step, decide_at)| ScheduleReply::Pending { step, decide_at }),
    ]
}

pub fn trigger() -> impl Strategy<Value = TriggerEvent> {
    let edge = prop_oneof![Just(TriggerEdge::On), Just(TriggerEdge::Off)];
    (uav(), schedule_id(), uav(), spot_ref(), any::<u32>(), edge, time(), time()).prop_map(
        |(uav, schedule, visitor, spot, epoch, edge, planned_time, actual_time)| TriggerEvent {
            uav,
            schedule,
            visitor,
            spot,
            epoch,
            edge,
            planned_time,
            actual_time,
        },
    )
}

pub fn guidance() -> impl Strategy<Value = Guidance> {
    (
        uav(),
        spot_ref(),
        time(),
        -PI..=PI,
        0.0..=messages::MAX_APPROACH_SPEED_M_S,
        0.0f64..1.0e5,
        any::<bool>(),
    )
        .prop_map(|(uav, spot, time, heading_correction_rad, approach_speed_m_s, distance_m, abort)| {
            Guidance { uav, spot, time, heading_correction_rad, approach_speed_m_s, distance_m, abort }
        })
}
