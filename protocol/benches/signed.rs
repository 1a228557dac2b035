//! Cost of the signature layer per message: sealing (encode, sign, encode the envelope) and
//! opening (decode the envelope and the message, check the roster, skew, ed25519 signature
//! and replay window) a spot announcement and a schedule commit, next to plain postcard
//! encode/decode of the same message, so the difference is what signing adds.
//!
//! `cargo bench -p ultraspot-protocol --bench signed`

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use ultraspot_protocol::signed::{Roster, Signer, SigningKey, Verifier, signed_encoding};
use ultraspot_protocol::time::NANOS_PER_SEC;
use ultraspot_protocol::*;

const SEED: [u8; 32] = [0xa; 32];
const NOW: CommonTime = CommonTime(1_767_225_600 * NANOS_PER_SEC);
const FORMAT: WireFormat = WireFormat::Postcard;
/// The key expression both messages are signed for and opened under.
const KEY: &str = "swarm/a/spot/s1";

fn uav(id: &str) -> UavId {
    UavId::new(id).expect("a valid id")
}

fn spot() -> SpotAnnouncement {
    SpotAnnouncement {
        owner: uav("a"),
        spot: SpotId::new("s1").expect("a valid id"),
        epoch: 1,
        beam_origin: Enu::new(0.0, 0.0, 50.0),
        centre: Enu::new(0.0, 5.0, 55.0),
        half_width_m: 0.9,
        half_depth_m: 1.0,
        valid_from: NOW,
        valid_until: NOW + 60 * NANOS_PER_SEC,
        withdrawn: false,
        transmitter_offset: None,
    }
}

fn commit() -> ScheduleRequest {
    ScheduleRequest::Commit(ScheduleStep {
        schedule: ScheduleId::new("a-1").expect("a valid id"),
        visitor: uav("a"),
        epoch: 1,
    })
}

/// Seal and open of `msg`, whose author (the signer) is `a`.
fn bench_message<M: Message + std::fmt::Debug>(
    c: &mut Criterion,
    name: &str,
    msg: M,
    author: fn(&M) -> UavId,
) {
    let mut group = c.benchmark_group(name);
    group.bench_function("encode (unsigned)", |b| b.iter(|| encode(black_box(&msg), FORMAT)));
    let plain = encode(&msg, FORMAT).expect("encodes");
    group.bench_function("decode (unsigned)", |b| b.iter(|| decode::<M>(black_box(&plain), FORMAT)));

    let mut signer = Signer::new(SigningKey::from_seed(&SEED), uav("a"), 1);
    group.bench_function("seal", |b| b.iter(|| signer.seal(black_box(&msg), KEY, FORMAT, NOW)));

    // Each open needs a counter the verifier has not seen: seal a fresh envelope per
    // iteration outside the timed part.
    let roster = Roster([(uav("a"), SigningKey::from_seed(&SEED).public_key())].into());
    let mut verifier = Verifier::new(roster, 5 * NANOS_PER_SEC);
    let encoding = signed_encoding(FORMAT);
    group.bench_function("open (verify)", |b| {
        b.iter_batched(
            || signer.seal(&msg, KEY, FORMAT, NOW).expect("seals"),
            |sealed| {
                let opened = verifier.open(&sealed, &encoding, KEY, NOW, author);
                assert!(opened.is_ok(), "a genuine envelope opens: {opened:?}");
                opened
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
    println!(
        "{name}: {} B plain, {} B sealed",
        plain.len(),
        signer.seal(&msg, KEY, FORMAT, NOW).map_or(0, |s| s.len())
    );
}

fn signatures(c: &mut Criterion) {
    bench_message(c, "spot announcement", spot(), |s| s.owner.clone());
    bench_message(c, "schedule commit", commit(), |r| r.visitor().clone());
}

criterion_group!(benches, signatures);
criterion_main!(benches);
