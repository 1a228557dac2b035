//! Golden bytes: one message of each type, encoded with postcard, byte for byte.
//!
//! If one of these fails, the wire format changed: every agent in the field, and every tool in
//! another language, would stop understanding this build. That is a protocol break. Bump the
//! message's `VERSION` and update the bytes deliberately, never just to make the test pass.

use ultraspot_protocol::*;

fn uav(s: &str) -> UavId {
    UavId::new(s).unwrap()
}

fn spot_ref() -> SpotRef {
    SpotRef { owner: uav("a"), spot: SpotId::new("s").unwrap() }
}

fn window() -> Window {
    Window {
        schedule: ScheduleId::new("k").unwrap(),
        visitor: uav("b"),
        spot: spot_ref(),
        epoch: 2,
        on_time: CommonTime(1_000),
        off_time: CommonTime(2_000),
        guard_ns: 100,
        commit_deadline: CommonTime(500),
    }
}

fn step() -> ScheduleStep {
    ScheduleStep { schedule: ScheduleId::new("k").unwrap(), visitor: uav("b"), epoch: 2 }
}

#[track_caller]
fn golden<M: Message + PartialEq + std::fmt::Debug>(msg: &M, hex: &str) {
    let bytes = encode(msg, WireFormat::Postcard).unwrap();
    let actual: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        actual,
        hex.replace(' ', ""),
        "PROTOCOL BREAK: the postcard encoding of `{}` changed. Agents built before this change \
         cannot decode it. Bump {}::VERSION if the change is intended.",
        M::KIND,
        M::KIND
    );
    let back: M = decode(&bytes, WireFormat::Postcard).unwrap();
    assert_eq!(&back, msg);
}

#[test]
fn pose() {
    golden(
        &Pose {
            uav: uav("b"),
            time: CommonTime(1),
            position: Enu::new(1.0, 2.0, 0.5),
            orientation: Quaternion::IDENTITY,
            velocity: Enu::new(1.0, 0.0, 0.0),
            fix: FixKind::Rtk,
        },
        // version 1 | "b" | time zigzag(1)=2 | 3 f64 | 4 f64 | 3 f64 | fix variant 2
        "01 0162 02 000000000000f03f 0000000000000040 000000000000e03f \
         000000000000f03f 0000000000000000 0000000000000000 0000000000000000 \
         000000000000f03f 0000000000000000 0000000000000000 02",
    );
}

#[test]
fn wiwi_sample() {
    golden(
        &WiWiSample {
            uav: uav("b"),
            device: DeviceId::new("fl").unwrap(),
            peer: uav("a"),
            seq: 300,
            time: CommonTime(1_000_000_000),
            phase_rad: 0.5,
            rssi_dbm: -60.0,
        },
        // seq 300 = varint ac 02; time zigzag(1e9) = 2e9 = varint 80 a8 d6 b9 07
        "01 0162 02666c 0161 ac02 80a8d6b907 000000000000e03f 0000000000004ec0",
    );
}

#[test]
fn spot_announcement() {
    golden(
        &SpotAnnouncement {
            owner: uav("a"),
            spot: SpotId::new("s").unwrap(),
            epoch: 3,
            beam_origin: Enu::new(0.0, 0.0, 10.0),
            centre: Enu::new(0.0, 5.0, 5.0),
            half_width_m: 0.9,
            half_depth_m: 1.0,
            valid_from: CommonTime(0),
            valid_until: CommonTime(60),
            withdrawn: false,
            transmitter_offset: Some(Enu::new(0.0, 0.0, -0.5)),
        },
        // version 2 | … | withdrawn 00 | transmitter_offset Some (01) + 3 f64
        "02 0161 0173 03 0000000000000000 0000000000000000 0000000000002440 \
         0000000000000000 0000000000001440 0000000000001440 cdccccccccccec3f \
         000000000000f03f 00 78 00 01 0000000000000000 0000000000000000 000000000000e0bf",
    );
}

#[test]
fn devices() {
    golden(
        &Devices {
            uav: uav("a"),
            master: Some(BodyVector::new(0.0, 0.0, -0.5)),
            slaves: vec![SlaveDevice {
                device: DeviceId::new("w1").unwrap(),
                peer: uav("c"),
                offset: BodyVector::new(0.5, 0.0, 0.0),
            }],
        },
        // version 1 | "a" | master Some + 3 f64 | 1 slave: "w1", "c", 3 f64
        "01 0161 01 0000000000000000 0000000000000000 000000000000e0bf \
         01 027731 0163 000000000000e03f 0000000000000000 0000000000000000",
    );
}

#[test]
fn estimate() {
    golden(
        &Estimate {
            uav: uav("b"),
            spot: spot_ref(),
            method: EstimateMethod::Fusion,
            time: CommonTime(10),
            entry_time: CommonTime(20),
            exit_time: CommonTime(30),
            entry_sigma_ns: 5,
            exit_sigma_ns: 6,
            distance_m: 7.0,
        },
        "01 0162 0161 0173 02 14 28 3c 0a 0c 0000000000001c40",
    );
}

#[test]
fn plan() {
    let plan = |status, window| Plan {
        uav: uav("b"),
        time: CommonTime(1),
        entries: vec![PlanEntry {
            spot: spot_ref(),
            entry_time: CommonTime(20),
            exit_time: CommonTime(30),
            status,
            window,
        }],
    };
    golden(
        &plan(PlanStatus::Committed, Some(window())),
        // Version 2; the entry's window is an option tag (01) and the window of the
        // `schedule_request` golden below.
        "02 0162 02 01 0161 0173 28 3c 02 01 016b 0162 0161 0173 02 d00f a01f c801 e807",
    );
    golden(&plan(PlanStatus::Ranked, None), "02 0162 02 01 0161 0173 28 3c 00 00");
}

#[test]
fn schedule_request() {
    golden(&ScheduleRequest::Propose(window()), "01 00 016b 0162 0161 0173 02 d00f a01f c801 e807");
    golden(&ScheduleRequest::Commit(step()), "01 02 016b 0162 02");
    golden(
        &ScheduleRequest::Abort { step: step(), reason: AbortReason::Other("x".into()) },
        "01 03 016b 0162 02 04 0178",
    );
    // Appended after Abort (3), so index 4; the value is an f64, 8 bytes little-endian
    // (1e9 bits = 41cd cd65 0000 0000).
    golden(
        &ScheduleRequest::Bid { window: window(), value: PassValue { expected_bits: 1e9 } },
        "01 04 016b 0162 0161 0173 02 d00f a01f c801 e807 0000000065cdcd41",
    );
}

#[test]
fn schedule_reply() {
    golden(&ScheduleReply::Accepted(step()), "01 00 016b 0162 02");
    golden(
        &ScheduleReply::Rejected {
            step: step(),
            reason: RejectReason::Overlap { other: ScheduleId::new("o").unwrap() },
        },
        "01 01 016b 0162 02 00 016f",
    );
    golden(&ScheduleReply::Counter(window()), "01 02 016b 0162 0161 0173 02 d00f a01f c801 e807");
    // Appended after Counter (2), so index 3; decide_at 1000 ns is zigzag 2000 = varint d00f.
    golden(&ScheduleReply::Pending { step: step(), decide_at: CommonTime(1000) }, "01 03 016b 0162 02 d00f");
}

#[test]
fn schedule_reply_reasons_keep_their_indices() {
    let rejected = |reason| ScheduleReply::Rejected { step: step(), reason };
    // The last of the original reasons is index 7 …
    golden(&rejected(RejectReason::InvalidWindow), "01 01 016b 0162 02 07");
    // … and the one appended after it is 8, here with limit 256 = varint 80 02.
    golden(&rejected(RejectReason::TooManySchedules { limit: 256 }), "01 01 016b 0162 02 08 8002");
}

#[test]
fn trigger_event() {
    golden(
        &TriggerEvent {
            uav: uav("a"),
            schedule: ScheduleId::new("k").unwrap(),
            visitor: uav("b"),
            spot: spot_ref(),
            epoch: 2,
            edge: TriggerEdge::Off,
            planned_time: CommonTime(1_000),
            actual_time: CommonTime(1_001),
        },
        "01 0161 016b 0162 0161 0173 02 01 d00f d20f",
    );
}

#[test]
fn guidance() {
    golden(
        &Guidance {
            uav: uav("b"),
            spot: spot_ref(),
            time: CommonTime(1_000),
            heading_correction_rad: 0.5,
            approach_speed_m_s: 1.5,
            distance_m: 8.0,
            abort: false,
        },
        "01 0162 0161 0173 d00f 000000000000e03f 000000000000f83f 0000000000002040 00",
    );
}
