//! What a user sees when a payload is wrong: every error names the message and the field.

use ultraspot_protocol::codec::MAX_PAYLOAD_BYTES;
use ultraspot_protocol::*;

const HAND_WRITTEN_SPOT: &str = include_str!("../testdata/spot.json");

fn spot_json() -> serde_json::Value {
    serde_json::from_str(HAND_WRITTEN_SPOT).unwrap()
}

#[track_caller]
fn json_error(value: &serde_json::Value) -> DecodeError {
    decode::<SpotAnnouncement>(value.to_string().as_bytes(), WireFormat::Json).unwrap_err()
}

#[test]
fn the_hand_written_spot_of_the_readme_decodes() {
    let spot: SpotAnnouncement = decode(HAND_WRITTEN_SPOT.as_bytes(), WireFormat::Json).unwrap();
    assert_eq!(spot.owner.as_str(), "uav-a");
    assert_eq!(spot.half_width_m, 0.9);
    // The beam points from (0, 5, 55) to (0, 0, 50): down and south at 45°.
    let axis = spot.beam_axis();
    assert!((axis.north + 0.5f64.sqrt()).abs() < 1e-12 && (axis.up + 0.5f64.sqrt()).abs() < 1e-12);
    // Zenoh's JSON encoding string selects the same decoder.
    let again: SpotAnnouncement =
        codec::decode_with_encoding(HAND_WRITTEN_SPOT.as_bytes(), "application/json").unwrap();
    assert_eq!(again, spot);
}

#[test]
fn a_truncated_json_payload_says_so() {
    let text = HAND_WRITTEN_SPOT.trim();
    let err = decode::<SpotAnnouncement>(&text.as_bytes()[..text.len() / 2], WireFormat::Json).unwrap_err();
    assert!(err.to_string().starts_with("spot: malformed"), "{err}");
    assert!(err.to_string().contains("EOF"), "{err}");
}

#[test]
fn a_truncated_postcard_payload_names_the_field_it_stopped_in() {
    let spot: SpotAnnouncement = decode(HAND_WRITTEN_SPOT.as_bytes(), WireFormat::Json).unwrap();
    let bytes = encode(&spot, WireFormat::Postcard).unwrap();
    // Cut inside `half_width_m`: version, owner, spot, epoch and six f64 precede it.
    let cut = 1 + 6 + 3 + 1 + 6 * 8 + 4;
    let err = decode::<SpotAnnouncement>(&bytes[..cut], WireFormat::Postcard).unwrap_err();
    assert_eq!(err.field(), Some("half_width_m"), "{err}");
    assert_eq!(err.to_string(), "spot: malformed at field `half_width_m`: payload is truncated");
}

#[test]
fn an_oversized_payload_is_refused_before_parsing() {
    let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
    let err = decode::<SpotAnnouncement>(&big, WireFormat::Json).unwrap_err();
    assert_eq!(err, DecodeError::TooLarge { kind: "spot", len: MAX_PAYLOAD_BYTES + 1 });
    assert!(err.to_string().contains("exceeds the 65536-byte limit"));
}

#[test]
fn trailing_bytes_are_refused() {
    let spot: SpotAnnouncement = decode(HAND_WRITTEN_SPOT.as_bytes(), WireFormat::Json).unwrap();
    let mut bytes = encode(&spot, WireFormat::Postcard).unwrap();
    bytes.push(0);
    let err = decode::<SpotAnnouncement>(&bytes, WireFormat::Postcard).unwrap_err();
    assert_eq!(err, DecodeError::TrailingBytes { kind: "spot", extra: 1 });
}

#[test]
fn nan_and_out_of_range_values_name_the_field() {
    // JSON has no NaN; a postcard payload can carry one.
    let mut spot: SpotAnnouncement = decode(HAND_WRITTEN_SPOT.as_bytes(), WireFormat::Json).unwrap();
    let mut bytes = postcard::to_stdvec(&(SpotAnnouncement::VERSION, &spot)).unwrap();
    let at = 1 + 6 + 3 + 1 + 6 * 8;
    bytes[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
    let err = decode::<SpotAnnouncement>(&bytes, WireFormat::Postcard).unwrap_err();
    assert_eq!(err.field(), Some("half_width_m"), "{err}");
    assert_eq!(err.to_string(), "spot: field `half_width_m` is NaN, not a finite number");

    let mut v = spot_json();
    v["centre"]["up"] = serde_json::json!(null);
    let err = json_error(&v);
    assert_eq!(err.field(), Some("centre.up"), "{err}");

    let mut v = spot_json();
    v["half_width_m"] = serde_json::json!(-1.0);
    assert_eq!(json_error(&v).field(), Some("half_width_m"));

    let mut v = spot_json();
    v["valid_until"] = serde_json::json!(1);
    assert_eq!(json_error(&v).to_string(), "spot: field `valid_until` is before `valid_from`");

    let mut v = spot_json();
    v["valid_from"] = serde_json::json!(-1);
    assert_eq!(json_error(&v).field(), Some("valid_from"));

    let mut v = spot_json();
    v["owner"] = serde_json::json!("uav/a");
    let err = json_error(&v);
    assert_eq!(err.field(), Some("owner"), "{err}");

    spot.centre = spot.beam_origin;
    assert!(matches!(encode(&spot, WireFormat::Json), Err(EncodeError::Invalid { .. })));
}

#[test]
fn a_spot_without_a_transmitter_offset_is_fixed_and_one_with_it_moves_with_its_owner() {
    let mut v = spot_json();
    v.as_object_mut().unwrap().remove("transmitter_offset");
    let fixed: SpotAnnouncement = decode(v.to_string().as_bytes(), WireFormat::Json).unwrap();
    assert_eq!(fixed.transmitter_offset, None);
    assert_eq!(fixed.centre_with_owner_at(&Enu::new(100.0, 0.0, 0.0)), fixed.centre);
    // Carried, with the transmitter 0.5 m below the body centre: the centre is 5 m south and
    // 5 m below the transmitter, wherever the owner is.
    let carried = SpotAnnouncement { transmitter_offset: Some(Enu::new(0.0, 0.0, -0.5)), ..fixed };
    assert_eq!(carried.centre_with_owner_at(&Enu::new(100.0, 0.0, 0.0)), Enu::new(100.0, -5.0, -5.5));
    let mut v = spot_json();
    v["transmitter_offset"]["up"] = serde_json::json!(-20.0);
    assert_eq!(json_error(&v).field(), Some("transmitter_offset.up"));
}

#[test]
fn wrong_or_missing_version_is_refused() {
    let mut v = spot_json();
    v["version"] = serde_json::json!(1);
    assert_eq!(json_error(&v), DecodeError::Version { kind: "spot", found: 1, expected: 2 });
    v.as_object_mut().unwrap().remove("version");
    assert_eq!(json_error(&v).field(), Some("version"));
    let err = decode::<Pose>(&[7, 0, 0], WireFormat::Postcard).unwrap_err();
    assert_eq!(err, DecodeError::Version { kind: "pose", found: 7, expected: 1 });
}

#[test]
fn missing_fields_and_wrong_shapes_name_the_field() {
    let mut v = spot_json();
    v.as_object_mut().unwrap().remove("half_depth_m");
    let err = json_error(&v);
    assert!(err.to_string().contains("missing field `half_depth_m`"), "{err}");

    let wiwi =
        r#"{"version":1,"uav":"b","device":"fl","peer":"a","seq":-1,"time":0,"phase_rad":0,"rssi_dbm":-60}"#;
    let err = decode::<WiWiSample>(wiwi.as_bytes(), WireFormat::Json).unwrap_err();
    assert_eq!(err.field(), Some("seq"), "{err}");

    let wiwi =
        r#"{"version":1,"uav":"b","device":"fl","peer":"a","seq":1,"time":0,"phase_rad":3.5,"rssi_dbm":-60}"#;
    let err = decode::<WiWiSample>(wiwi.as_bytes(), WireFormat::Json).unwrap_err();
    assert_eq!(err.to_string(), "wiwi: field `phase_rad` is 3.5 rad, outside (−π, π]");
}

/// The field a postcard payload cut after `len` bytes stops in.
fn truncated_field<M: Message + std::fmt::Debug>(msg: &M, len: usize) -> String {
    let bytes = encode(msg, WireFormat::Postcard).unwrap();
    decode::<M>(&bytes[..len], WireFormat::Postcard).unwrap_err().field().unwrap().to_owned()
}

#[test]
fn truncation_names_nested_fields_list_entries_and_variants() {
    let spot: SpotAnnouncement = decode(HAND_WRITTEN_SPOT.as_bytes(), WireFormat::Json).unwrap();
    // version, owner (6), spot (3), epoch, beam_origin (24), centre.east and .north (16), then 4
    // bytes into centre.up.
    assert_eq!(truncated_field(&spot, 1 + 6 + 3 + 1 + 24 + 16 + 4), "centre.up");

    let a = UavId::new("a").unwrap();
    let entry = PlanEntry {
        spot: SpotRef { owner: a.clone(), spot: SpotId::new("s").unwrap() },
        entry_time: CommonTime(1),
        exit_time: CommonTime(2),
        status: PlanStatus::Ranked,
        window: None,
    };
    let plan = Plan { uav: a.clone(), time: CommonTime(0), entries: vec![entry.clone(), entry] };
    // version, uav, time, list length, entry 0 (2 + 2 + 1 + 1 + 1 + 1 bytes), entry 1's owner
    // and spot, then nothing of its entry_time.
    assert_eq!(truncated_field(&plan, 1 + 2 + 1 + 1 + 8 + 4), "entries[1].entry_time");

    let propose = ScheduleRequest::Commit(ScheduleStep {
        schedule: ScheduleId::new("k").unwrap(),
        visitor: a,
        epoch: 3,
    });
    // version, variant, schedule, visitor: the epoch is missing.
    assert_eq!(truncated_field(&propose, 1 + 1 + 2 + 2), "commit.epoch");
}

#[test]
fn a_plan_window_for_another_spot_or_an_old_plan_is_refused() {
    let entry = serde_json::json!({
        "spot": {"owner": "a", "spot": "s1"}, "entry_time": 20, "exit_time": 30, "status": "committed",
        "window": {"schedule": "k", "visitor": "b", "spot": {"owner": "a", "spot": "s2"}, "epoch": 1,
                   "on_time": 10, "off_time": 40, "guard_ns": 0, "commit_deadline": 5},
    });
    let mut plan = serde_json::json!({"version": 2, "uav": "b", "time": 1, "entries": [entry]});
    let err = decode::<Plan>(plan.to_string().as_bytes(), WireFormat::Json).unwrap_err();
    assert_eq!(err.field(), Some("entries[0].window.spot"), "{err}");
    assert_eq!(err.to_string(), "plan: field `entries[0].window.spot` is a/s2, the entry is for a/s1");
    // A version 1 plan (no windows; JSON tools may leave the field out) is a version mismatch.
    plan["entries"][0].as_object_mut().unwrap().remove("window");
    let ok: Plan = decode(plan.to_string().as_bytes(), WireFormat::Json).unwrap();
    assert_eq!(ok.entries[0].window, None);
    plan["version"] = serde_json::json!(1);
    let err = decode::<Plan>(plan.to_string().as_bytes(), WireFormat::Json).unwrap_err();
    assert_eq!(err, DecodeError::Version { kind: "plan", found: 1, expected: 2 });
}
