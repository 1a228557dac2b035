//! The JSON Lines flight log: streaming, line numbers in every error, foreign logs accepted.

mod common;

use std::io::Cursor;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use ultraspot_protocol::lifecycle::*;
use ultraspot_protocol::log::*;
use ultraspot_protocol::*;

fn meta() -> LogRecord {
    LogRecord::Meta(LogMeta {
        version: LOG_VERSION,
        lambda_m: WIWI_WAVELENGTH_M,
        origin: Geodetic::new(35.7, 139.5, 40.0),
        uavs: vec![UavId::new("a").unwrap(), UavId::new("b").unwrap()],
        devices: vec![DeviceMount {
            uav: UavId::new("b").unwrap(),
            device: DeviceId::new("fl").unwrap(),
            offset: BodyVector::new(0.3, 0.3, -0.1),
        }],
    })
}

fn record() -> impl Strategy<Value = LogRecord> {
    let gnss =
        (common::uav(), common::time(), -90.0f64..90.0, -180.0f64..180.0, -100.0f64..1000.0, common::fix())
            .prop_map(|(uav, time, lat_deg, lon_deg, alt_m, fix)| GnssFix {
                uav,
                time,
                lat_deg,
                lon_deg,
                alt_m,
                fix,
            });
    let truth = (common::uav(), common::spot_ref(), common::interval())
        .prop_map(|(uav, spot, (entry_time, exit_time))| Truth { uav, spot, entry_time, exit_time });
    prop_oneof![
        Just(meta()),
        common::pose().prop_map(LogRecord::Pose),
        gnss.prop_map(LogRecord::Gnss),
        common::wiwi().prop_map(LogRecord::Wiwi),
        common::spot().prop_map(LogRecord::Spot),
        truth.prop_map(LogRecord::Truth),
        common::estimate().prop_map(LogRecord::Estimate),
        common::devices().prop_map(LogRecord::Devices),
        common::trigger().prop_map(LogRecord::Fired),
        schedule_record().prop_map(LogRecord::Schedule),
        (common::uav(), common::time(), common::window())
            .prop_map(|(uav, time, window)| LogRecord::Armed(ArmedRecord { uav, time, window })),
        (common::uav(), common::time(), common::uav(), common::step(), any::<bool>(), 0..4usize).prop_map(
            |(uav, time, owner, step, dropped, kind)| {
                let kind =
                    [RequestKind::Propose, RequestKind::Revise, RequestKind::Commit, RequestKind::Abort]
                        [kind];
                LogRecord::Request(RequestRecord { uav, time, owner, kind, step, dropped })
            }
        ),
        (common::uav(), common::time(), common::uav(), any::<i64>(), 0..4usize).prop_map(
            |(uav, time, peer, offset_ns, which)| {
                let change = match which {
                    0 => PeerChange::Alive,
                    1 => PeerChange::Lost,
                    2 => PeerChange::ClocksDisagree { offset_ns },
                    _ => PeerChange::ClocksAgree { offset_ns },
                };
                LogRecord::Peer(PeerRecord { uav, time, peer, change })
            }
        ),
        (any::<u32>(), any::<u64>()).prop_map(|(poses, triggers)| LogRecord::Summary(
            serde_json::json!({"poses": poses, "triggers": triggers, "heard": {"spots": 1}})
        )),
    ]
}

fn schedule_record() -> impl Strategy<Value = ScheduleRecord> {
    let change = prop_oneof![
        common::window().prop_map(|window| ScheduleChange::Proposed { window }),
        (common::window(), common::time())
            .prop_map(|(window, decide_at)| ScheduleChange::Pending { window, decide_at }),
        common::window().prop_map(|window| ScheduleChange::Accepted { window }),
        common::window().prop_map(|window| ScheduleChange::Countered { window }),
        common::window().prop_map(|window| ScheduleChange::Committed { window }),
        (any::<u32>(), common::window())
            .prop_map(|(previous_epoch, window)| ScheduleChange::Revised { previous_epoch, window }),
        (common::step(), common::reject_reason())
            .prop_map(|(step, reason)| ScheduleChange::Rejected { step, reason }),
        (common::step(), common::abort_reason())
            .prop_map(|(step, reason)| ScheduleChange::Aborted { step, reason }),
        (common::step(), common::abort_reason(), 0..5usize).prop_map(|(step, reason, which)| {
            let cause = match which {
                0 => ReleaseCause::Lapsed,
                1 => ReleaseCause::Aborted(reason),
                2 => ReleaseCause::Revised,
                3 => ReleaseCause::SpotUnavailable,
                _ => ReleaseCause::ClockUncertain,
            };
            ScheduleChange::Released { step, cause }
        }),
    ];
    (common::uav(), common::time(), any::<bool>(), change).prop_map(|(uav, time, owner, change)| {
        ScheduleRecord { uav, time, role: if owner { Role::Owner } else { Role::Visitor }, change }
    })
}

fn read_all(text: &str) -> Vec<Result<LogRecord, LogError>> {
    LogReader::new(Cursor::new(text.as_bytes().to_vec())).collect()
}

proptest! {
    #![proptest_config(ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct("tests/flight_log.proptest-regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn written_logs_read_back_identically(records in proptest::collection::vec(record(), 0..20)) {
        let mut writer = LogWriter::new(Vec::new());
        for r in &records {
            writer.write(r).unwrap();
        }
        let bytes = writer.into_inner();
        let back: Vec<LogRecord> = LogReader::new(Cursor::new(bytes)).map(|r| r.unwrap()).collect();
        prop_assert_eq!(back, records);
    }

    #[test]
    fn a_schedule_records_event_name_is_its_json_tag(record in schedule_record()) {
        let json = serde_json::to_value(&record).unwrap();
        prop_assert_eq!(json["event"].as_str(), Some(record.change.event()));
    }
}

#[test]
fn records_use_the_wire_json_field_names() {
    let line = r#"{"type":"wiwi","uav":"b","device":"fl","peer":"a","seq":7,"time":1000,"phase_rad":0.5,"rssi_dbm":-60.0}"#;
    let records = read_all(line);
    let Ok(LogRecord::Wiwi(w)) = &records[0] else { panic!("{records:?}") };
    assert_eq!((w.seq, w.phase_rad, w.rssi_dbm), (7, 0.5, -60.0));
}

#[test]
fn an_agents_lifecycle_records_read_from_their_documented_form() {
    let window = r#"{"schedule":"s1-1","visitor":"b","spot":{"owner":"a","spot":"s1"},"epoch":2,"on_time":5000,"off_time":6000,"guard_ns":100,"commit_deadline":4000}"#;
    let text = format!(
        "{}\n{}\n{}\n{}\n",
        format_args!(
            r#"{{"type":"schedule","uav":"b","time":3000,"role":"visitor","event":"committed","window":{window}}}"#
        ),
        r#"{"type":"schedule","uav":"a","time":7000,"role":"owner","event":"released","step":{"schedule":"s1-1","visitor":"b","epoch":2},"cause":{"aborted":"peer_lost"}}"#,
        format_args!(r#"{{"type":"armed","uav":"b","time":3001,"window":{window}}}"#),
        r#"{"type":"peer","uav":"b","time":9000,"peer":"a","event":"clocks_disagree","offset_ns":-250000000}"#,
    );
    let records: Vec<LogRecord> = read_all(&text).into_iter().map(Result::unwrap).collect();
    let LogRecord::Schedule(committed) = &records[0] else { panic!("{records:?}") };
    assert_eq!((committed.role, committed.time), (Role::Visitor, CommonTime(3000)));
    let ScheduleChange::Committed { window } = &committed.change else { panic!("{committed:?}") };
    assert_eq!((window.epoch, window.on_time, window.off_time), (2, CommonTime(5000), CommonTime(6000)));
    let LogRecord::Schedule(released) = &records[1] else { panic!("{records:?}") };
    assert_eq!(
        released.change,
        ScheduleChange::Released {
            step: ScheduleStep {
                schedule: ScheduleId::new("s1-1").unwrap(),
                visitor: UavId::new("b").unwrap(),
                epoch: 2
            },
            cause: ReleaseCause::Aborted(AbortReason::PeerLost),
        }
    );
    assert!(released.change.ends_schedule());
    let LogRecord::Armed(armed) = &records[2] else { panic!("{records:?}") };
    assert_eq!(armed.window.guard_ns, 100);
    let LogRecord::Peer(peer) = &records[3] else { panic!("{records:?}") };
    assert_eq!(peer.change, PeerChange::ClocksDisagree { offset_ns: -250_000_000 });
}

#[test]
fn a_pending_record_carries_the_window_and_the_owners_decision_time() {
    let line = r#"{"type":"schedule","uav":"b","time":3000,"role":"visitor","event":"pending","window":{"schedule":"s1-1","visitor":"b","spot":{"owner":"a","spot":"s1"},"epoch":1,"on_time":50000,"off_time":60000,"guard_ns":100,"commit_deadline":40000},"decide_at":30000}"#;
    let records = read_all(line);
    let Ok(LogRecord::Schedule(pending)) = &records[0] else { panic!("{records:?}") };
    let ScheduleChange::Pending { window, decide_at } = &pending.change else { panic!("{pending:?}") };
    assert_eq!((window.on_time, *decide_at), (CommonTime(50000), CommonTime(30000)));
    assert_eq!(pending.change.event(), "pending");
    assert!(!pending.change.ends_epoch(), "a pending proposal is still open");
    let negative = line.replace(r#""decide_at":30000"#, r#""decide_at":-1"#);
    let err = read_all(&negative)[0].as_ref().unwrap_err().to_string();
    assert!(err.contains("decide_at"), "{err}");
}

#[test]
fn a_revision_ends_an_epoch_but_not_the_schedule() {
    let step =
        ScheduleStep { schedule: ScheduleId::new("s").unwrap(), visitor: UavId::new("b").unwrap(), epoch: 1 };
    let revised = ScheduleChange::Released { step: step.clone(), cause: ReleaseCause::Revised };
    assert!(revised.ends_epoch() && !revised.ends_schedule());
    let lapsed = ScheduleChange::Released { step, cause: ReleaseCause::Lapsed };
    assert!(lapsed.ends_epoch() && lapsed.ends_schedule());
}

#[test]
fn a_summary_must_be_an_object_and_a_window_must_be_ordered() {
    let results = read_all(concat!(
        r#"{"type":"summary","poses":3}"#,
        "\n",
        r#"{"type":"armed","uav":"b","time":1,"window":{"schedule":"s","visitor":"b","spot":{"owner":"a","spot":"s1"},"epoch":1,"on_time":9,"off_time":5,"guard_ns":0,"commit_deadline":1}}"#,
        "\n",
    ));
    assert!(matches!(&results[0], Ok(LogRecord::Summary(v)) if v["poses"] == 3), "{results:?}");
    let err = results[1].as_ref().unwrap_err().to_string();
    assert!(err.starts_with("line 2: field `window.off_time`"), "{err}");
}

#[test]
fn errors_carry_the_line_number_and_reading_goes_on() {
    let good = r#"{"type":"truth","uav":"b","spot":{"owner":"a","spot":"s"},"entry_time":1,"exit_time":2}"#;
    let text = format!(
        "{good}\n\n{}\n{}\nnot json\n{good}\n",
        r#"{"type":"wiwi","uav":"b","device":"fl","peer":"a","seq":7,"time":1000,"phase_rad":0.5,"rssi_dbm":12}"#,
        r#"{"type":"gnss","uav":"b","time":1,"lat_deg":95,"lon_deg":0,"alt_m":0,"fix":"rtk"}"#,
    );
    let results = read_all(&text);
    assert_eq!(results.len(), 5, "blank line skipped, every other line reported");
    let err = |i: usize| results[i].as_ref().unwrap_err().to_string();
    assert_eq!(err(1), "line 3: field `rssi_dbm` is 12 dBm, outside -130…0 dBm");
    assert_eq!(err(2), "line 4: field `lat_deg` is 95 °, outside -90…90 °");
    assert!(err(3).starts_with("line 5: malformed"), "{}", err(3));
    assert!(results[4].is_ok());
}

#[test]
fn unknown_record_types_and_missing_fields_are_named() {
    let results = read_all("{\"type\":\"lidar\",\"x\":1}\n{\"type\":\"pose\",\"uav\":\"b\"}\n");
    let e0 = results[0].as_ref().unwrap_err().to_string();
    assert!(e0.starts_with("line 1: malformed") && e0.contains("lidar"), "{e0}");
    let e1 = results[1].as_ref().unwrap_err().to_string();
    assert!(e1.starts_with("line 2: malformed") && e1.contains("missing field `time`"), "{e1}");
}

#[test]
fn foreign_logs_with_extra_fields_load() {
    let line = r#"{"type":"truth","uav":"b","spot":{"owner":"a","spot":"s"},"entry_time":1,"exit_time":2,"comment":"from the STSU timestamps"}"#;
    assert!(read_all(line)[0].is_ok());
}

#[test]
fn an_overlong_line_is_an_error_and_the_next_line_still_reads() {
    let good = r#"{"type":"truth","uav":"b","spot":{"owner":"a","spot":"s"},"entry_time":1,"exit_time":2}"#;
    let text = format!("{}\n{good}\n", "x".repeat(MAX_LOG_LINE_BYTES + 10));
    let results = read_all(&text);
    assert_eq!(results.len(), 2);
    assert_eq!(
        results[0].as_ref().unwrap_err().to_string(),
        format!("line 1: line longer than {MAX_LOG_LINE_BYTES} bytes")
    );
    assert!(results[1].is_ok());
}

#[test]
fn a_newer_log_version_is_refused() {
    let LogRecord::Meta(mut m) = meta() else { unreachable!() };
    m.version = LOG_VERSION + 1;
    let line = serde_json::to_string(&LogRecord::Meta(m)).unwrap();
    let err = read_all(&line).remove(0).unwrap_err().to_string();
    assert!(err.starts_with("line 1: field `version` is 2"), "{err}");
}

#[test]
fn the_shipped_sample_log_reads_cleanly() {
    let text = include_str!("../testdata/sample-flight.jsonl");
    let records: Vec<LogRecord> = read_all(text).into_iter().map(|r| r.unwrap()).collect();
    assert!(matches!(records[0], LogRecord::Meta(_)));
    assert!(records.iter().any(|r| matches!(r, LogRecord::Truth(_))));
}
