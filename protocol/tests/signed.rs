//! Signed envelopes: what a receiver accepts, what it refuses and counts, and the envelope's
//! wire format.

mod common;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use ultraspot_protocol::signed::{
    Refused, Rejection, Roster, Signed, Signer, SigningKey, Verifier, decode_unverified, signed_encoding,
};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::*;

const A_SEED: [u8; 32] = [0xa; 32];
const B_SEED: [u8; 32] = [0xb; 32];
const MALLORY_SEED: [u8; 32] = [0x3; 32];
/// Common time of the tests, ns.
const NOW: CommonTime = CommonTime(1_767_225_600 * NANOS_PER_SEC);
const SKEW_NS: i64 = 2 * NANOS_PER_SEC;
const FORMAT: WireFormat = WireFormat::Postcard;
/// The key expression the tests' envelopes are signed for and received under.
const KEY: &str = "swarm/a/spot/s1";

fn uav(id: &str) -> UavId {
    UavId::new(id).unwrap()
}

/// The roster of a two-UAV swarm, `a` and `b`.
fn verifier() -> Verifier {
    let roster = Roster(
        [
            (uav("a"), SigningKey::from_seed(&A_SEED).public_key()),
            (uav("b"), SigningKey::from_seed(&B_SEED).public_key()),
        ]
        .into(),
    );
    Verifier::new(roster, SKEW_NS)
}

fn signer(seed: &[u8; 32], id: &str) -> Signer {
    Signer::new(SigningKey::from_seed(seed), uav(id), 1)
}

fn spot() -> SpotAnnouncement {
    SpotAnnouncement {
        owner: uav("a"),
        spot: SpotId::new("s1").unwrap(),
        epoch: 1,
        beam_origin: Enu::new(0.0, 0.0, 50.0),
        centre: Enu::new(0.0, 5.0, 55.0),
        half_width_m: 0.9,
        half_depth_m: 1.0,
        valid_from: NOW,
        valid_until: NOW + 60 * NANOS_PER_SEC,
        withdrawn: false,
        transmitter_offset: Some(Enu::ZERO),
    }
}

fn commit() -> ScheduleRequest {
    ScheduleRequest::Commit(ScheduleStep {
        schedule: ScheduleId::new("b-1").unwrap(),
        visitor: uav("b"),
        epoch: 1,
    })
}

/// The author of a request: the visitor it speaks for.
fn visitor(request: &ScheduleRequest) -> UavId {
    request.visitor().clone()
}

fn open_spot(v: &mut Verifier, bytes: &[u8], encoding: &str) -> Result<SpotAnnouncement, Refused> {
    v.open(bytes, encoding, KEY, NOW, |s: &SpotAnnouncement| s.owner.clone())
}

fn open_request(v: &mut Verifier, bytes: &[u8]) -> Result<ScheduleRequest, Refused> {
    v.open(bytes, &signed_encoding(FORMAT), KEY, NOW, visitor)
}

#[track_caller]
fn assert_rejected<M: std::fmt::Debug>(result: Result<M, Refused>, expected: Rejection) {
    match result {
        Err(Refused::Rejected { reason, .. }) => assert_eq!(reason, expected),
        other => panic!("expected a {expected} rejection, got {other:?}"),
    }
}

#[test]
fn a_spot_signed_by_its_owner_opens() {
    let mut v = verifier();
    let bytes = signer(&A_SEED, "a").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    assert_eq!(open_spot(&mut v, &bytes, &signed_encoding(FORMAT)).unwrap(), spot());
    assert_eq!(v.counts().accepted, 1);
    assert_eq!(v.counts().total_rejected(), 0);
}

#[test]
fn a_forged_spot_is_rejected_for_its_signature() {
    // Mallory claims to be `a` but holds another key.
    let mut v = verifier();
    let bytes = signer(&MALLORY_SEED, "a").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    assert_rejected(open_spot(&mut v, &bytes, &signed_encoding(FORMAT)), Rejection::BadSignature);
    assert_eq!(v.counts().rejected(Rejection::BadSignature), 1);
    assert_eq!(v.counts().accepted, 0);
}

#[test]
fn a_spot_with_a_changed_payload_is_rejected_for_its_signature() {
    let mut v = verifier();
    let bytes = signer(&A_SEED, "a").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    let mut envelope: Signed = decode(&bytes, FORMAT).unwrap();
    envelope.payload = encode(&SpotAnnouncement { half_width_m: 20.0, ..spot() }, FORMAT).unwrap();
    let tampered = encode(&envelope, FORMAT).unwrap();
    assert_rejected(open_spot(&mut v, &tampered, &signed_encoding(FORMAT)), Rejection::BadSignature);
}

#[test]
fn a_spot_signed_by_another_uav_of_the_swarm_is_rejected() {
    // `b` holds a valid key, but a spot of `a` is `a`'s to announce.
    let mut v = verifier();
    let bytes = signer(&B_SEED, "b").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    assert_rejected(open_spot(&mut v, &bytes, &signed_encoding(FORMAT)), Rejection::NotTheAuthor);
}

#[test]
fn an_unsigned_spot_is_rejected_where_signatures_are_required() {
    let mut v = verifier();
    let bytes = encode(&spot(), FORMAT).unwrap();
    assert_rejected(open_spot(&mut v, &bytes, FORMAT.encoding()), Rejection::Unsigned);
    assert_eq!(v.counts().rejected(Rejection::Unsigned), 1);
}

#[test]
fn a_replayed_commit_is_rejected_and_counted() {
    let mut v = verifier();
    let bytes = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW).unwrap();
    assert_eq!(open_request(&mut v, &bytes).unwrap(), commit());
    assert_rejected(open_request(&mut v, &bytes), Rejection::Replayed);
    assert_rejected(open_request(&mut v, &bytes), Rejection::Replayed);
    assert_eq!(v.counts().rejected(Rejection::Replayed), 2);
    assert_eq!(v.counts().accepted, 1);
}

#[test]
fn a_commit_signed_by_an_unknown_key_is_rejected() {
    let mut v = verifier();
    let mallory = ScheduleRequest::Commit(ScheduleStep {
        schedule: ScheduleId::new("m-1").unwrap(),
        visitor: uav("mallory"),
        epoch: 1,
    });
    let bytes = signer(&MALLORY_SEED, "mallory").seal(&mallory, KEY, FORMAT, NOW).unwrap();
    assert_rejected(open_request(&mut v, &bytes), Rejection::UnknownSender);
    assert_eq!(v.counts().rejected(Rejection::UnknownSender), 1);
}

#[test]
fn a_message_signed_outside_the_skew_is_stale() {
    let mut v = verifier();
    let old = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW - SKEW_NS - 1).unwrap();
    assert_rejected(open_request(&mut v, &old), Rejection::Stale);
    let ahead = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW + SKEW_NS + 1).unwrap();
    assert_rejected(open_request(&mut v, &ahead), Rejection::Stale);
}

#[test]
fn a_refused_message_does_not_advance_the_replay_window() {
    // A forgery with a huge counter must not push the sender's genuine messages out.
    let mut v = verifier();
    let forged = Signer::new(SigningKey::from_seed(&MALLORY_SEED), uav("b"), u64::MAX - 1)
        .seal(&commit(), KEY, FORMAT, NOW)
        .unwrap();
    assert_rejected(open_request(&mut v, &forged), Rejection::BadSignature);
    let genuine = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW).unwrap();
    assert_eq!(open_request(&mut v, &genuine).unwrap(), commit());
}

#[test]
fn messages_of_one_sender_may_arrive_out_of_order_but_only_once() {
    let mut v = verifier();
    let mut b = signer(&B_SEED, "b");
    let sealed: Vec<Vec<u8>> = (0..3).map(|_| b.seal(&commit(), KEY, FORMAT, NOW).unwrap()).collect();
    for i in [2, 0, 1] {
        assert!(open_request(&mut v, &sealed[i]).is_ok(), "message {i}");
    }
    for bytes in &sealed {
        assert_rejected(open_request(&mut v, bytes), Rejection::Replayed);
    }
}

#[test]
fn counters_are_per_message_kind_so_one_stream_cannot_starve_another() {
    // A pose sent after a request may be verified first (separate Zenoh queues).
    let mut v = verifier();
    let mut a = signer(&A_SEED, "a");
    let first = a.seal(&spot(), KEY, FORMAT, NOW).unwrap();
    let mut later = a.sign("pose", KEY, vec![1], NOW);
    for _ in 0..2 * signed::REPLAY_WINDOW {
        later = a.sign("pose", KEY, vec![1], NOW);
    }
    assert_eq!(v.verify("pose", KEY, &later, NOW), Ok(()));
    assert!(open_spot(&mut v, &first, &signed_encoding(FORMAT)).is_ok());
}

#[test]
fn a_genuine_payload_put_under_another_key_than_it_was_signed_for_is_refused() {
    // a's spot, signed for its cell's key, re-put by someone else under another cell's key (or
    // a reply moved to another owner's schedule key): the bytes are a's, the key is not.
    let bytes = signer(&A_SEED, "a").seal(&spot(), "swarm/@area/e0n0/a/s1", FORMAT, NOW).unwrap();
    let mut v = verifier();
    let moved =
        v.open(&bytes, &signed_encoding(FORMAT), "swarm/@area/e9n9/a/s1", NOW, |s: &SpotAnnouncement| {
            s.owner.clone()
        });
    assert_rejected(moved, Rejection::BadSignature);
    let at_home =
        v.open(&bytes, &signed_encoding(FORMAT), "swarm/@area/e0n0/a/s1", NOW, |s: &SpotAnnouncement| {
            s.owner.clone()
        });
    assert_eq!(at_home.ok(), Some(spot()), "under the key it was signed for, the same bytes open");
}

#[test]
fn each_sender_is_reported_once_per_reason() {
    let mut v = verifier();
    let bytes = signer(&MALLORY_SEED, "a").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    let firsts: Vec<bool> = (0..3)
        .map(|_| match open_spot(&mut v, &bytes, &signed_encoding(FORMAT)) {
            Err(Refused::Rejected { first, .. }) => first,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(firsts, [true, false, false]);
    assert_eq!(v.counts().rejected(Rejection::BadSignature), 3, "every one is counted");
}

#[test]
fn displays_read_signed_and_plain_payloads_alike() {
    let signed = signer(&A_SEED, "a").seal(&spot(), KEY, FORMAT, NOW).unwrap();
    let plain = encode(&spot(), FORMAT).unwrap();
    assert_eq!(decode_unverified::<SpotAnnouncement>(&signed, &signed_encoding(FORMAT)).unwrap(), spot());
    assert_eq!(decode_unverified::<SpotAnnouncement>(&plain, FORMAT.encoding()).unwrap(), spot());
}

#[test]
fn golden_envelope() {
    // ed25519 signatures are deterministic, so the whole envelope is fixed bytes. A failure is
    // a PROTOCOL BREAK: agents built before it reject every signed message of this build.
    let envelope = Signer::new(SigningKey::from_seed(&A_SEED), uav("a"), 7).sign(
        "pose",
        "swarm/a/pose",
        vec![1, 2],
        CommonTime(9),
    );
    let bytes = encode(&envelope, WireFormat::Postcard).unwrap();
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        hex,
        concat!(
            "02",     // envelope version
            "0161",   // sender "a"
            "07",     // counter
            "12",     // time 9 ns (zigzag varint)
            "020102", // payload
            "40",     // 64 signature bytes, over
            //           ("ultraspot/signed/v2", "pose", "swarm/a/pose", "a", 7, 9, [1, 2]):
            // (checked against Node.js's crypto.sign of the same bytes)
            "d8502d45e1cc205a2aa9546b89bad46a183d5a11d16cc6b3c07ea01d296ee4d1",
            "18e73b86f4f4787f72ffdeeebae450225679f4a680cca27c7c17a5f8c6d97f09"
        ),
        "PROTOCOL BREAK: the postcard encoding of `signed` changed; bump Signed::VERSION if intended"
    );
    assert_eq!(decode::<Signed>(&bytes, WireFormat::Postcard).unwrap(), envelope);
}

fn request() -> impl Strategy<Value = ScheduleRequest> {
    common::request()
}

proptest! {
    #![proptest_config(ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct("tests/signed.proptest-regressions"))),
        cases: 64,
        ..ProptestConfig::default()
    })]

    /// What a roster member seals, a receiver opens unchanged, in both formats.
    #[test]
    fn sealed_requests_open_unchanged(m in request()) {
        for format in [WireFormat::Postcard, WireFormat::Json] {
            let author = visitor(&m).clone();
            let key = SigningKey::from_seed(&B_SEED);
            let mut v = Verifier::new(Roster([(author.clone(), key.public_key())].into()), SKEW_NS);
            let bytes = Signer::new(key, author, 1).seal(&m, KEY, format, NOW).unwrap();
            let opened = v.open(&bytes, &signed_encoding(format), KEY, NOW, visitor).unwrap();
            prop_assert_eq!(opened, m.clone());
        }
    }

    /// No single flipped bit of a sealed message is ever accepted.
    #[test]
    fn every_flipped_bit_is_refused(byte in 0usize..1000, bit in 0u8..8) {
        let bytes = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW).unwrap();
        let mut tampered = bytes.clone();
        let i = byte % tampered.len();
        tampered[i] ^= 1 << bit;
        prop_assert!(open_request(&mut verifier(), &tampered).is_err(), "byte {} bit {}", i, bit);
    }
}

#[test]
fn an_envelope_signed_before_the_receiver_started_is_refused_though_its_counter_is_new() {
    // A commit captured a second before the owner restarted, replayed within the skew: the
    // restarted owner's replay window is empty, so only its start-up instant tells.
    let captured = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW - NANOS_PER_SEC).unwrap();
    let mut restarted = verifier().refusing_before(NOW);
    let opened = restarted
        .open::<ScheduleRequest>(&captured, &signed_encoding(FORMAT), KEY, NOW, |r| r.visitor().clone());
    assert!(matches!(opened, Err(Refused::Rejected { reason: Rejection::BeforeStart, .. })), "{opened:?}");
    // Signed after the start, the same message opens.
    let fresh = signer(&B_SEED, "b").seal(&commit(), KEY, FORMAT, NOW).unwrap();
    assert!(
        restarted
            .open::<ScheduleRequest>(&fresh, &signed_encoding(FORMAT), KEY, NOW, |r| r.visitor().clone())
            .is_ok()
    );
    assert_eq!(restarted.counts().rejected(Rejection::BeforeStart), 1);
}

#[test]
fn a_sender_left_out_of_a_replaced_roster_is_refused_from_then_on() {
    let mut verifier = verifier();
    let mut b = signer(&B_SEED, "b");
    let open = |verifier: &mut Verifier, sealed: &[u8]| {
        verifier.open::<ScheduleRequest>(sealed, &signed_encoding(FORMAT), KEY, NOW, |r| r.visitor().clone())
    };
    assert!(open(&mut verifier, &b.seal(&commit(), KEY, FORMAT, NOW).unwrap()).is_ok());
    // b revoked: the roster read again holds a only.
    verifier.set_roster(Roster([(uav("a"), SigningKey::from_seed(&A_SEED).public_key())].into()));
    let refused = open(&mut verifier, &b.seal(&commit(), KEY, FORMAT, NOW).unwrap());
    assert!(
        matches!(refused, Err(Refused::Rejected { reason: Rejection::UnknownSender, .. })),
        "{refused:?}"
    );
}
