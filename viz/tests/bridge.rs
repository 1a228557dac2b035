//! The bridge on loopback Zenoh: good samples reach the recording, bad ones are counted; over
//! the swarm's mTLS router it joins as an operator and draws signed payloads.

mod support;

use std::future::IntoFuture;
use std::time::Duration;

use support::Contents;
use tokio::time::timeout;
use ultraspot_protocol::{
    CommonTime, Enu, FixKind, Keys, Pose, Quaternion, SpotAnnouncement, SpotId, Topic, UavId, WireFormat,
    encode,
};
use ultraspot_viz::Recorder;
use ultraspot_viz::bridge::{self, BridgeConfig};
use ultraspot_viz::paths;

const STEP: Duration = Duration::from_secs(10);

/// Fails the test instead of hanging it.
async fn within<T>(what: &str, f: impl IntoFuture<Output = T>) -> T {
    timeout(STEP, f).await.unwrap_or_else(|_| panic!("timed out: {what}"))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn peer_config(listen: Option<&str>, connect: Option<&str>) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    if let Some(l) = listen {
        config.insert_json5("listen/endpoints", &format!("[\"{l}\"]")).unwrap();
    }
    if let Some(c) = connect {
        config.insert_json5("connect/endpoints", &format!("[\"{c}\"]")).unwrap();
    }
    config
}

/// A bridge recording into a file until [`RunningBridge::stop`].
struct RunningBridge {
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<bridge::Counts>,
}

impl RunningBridge {
    fn start(config: BridgeConfig, file: &std::path::Path) -> RunningBridge {
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let mut recorder = Recorder::save(file).unwrap();
        let task = tokio::spawn(async move {
            let counts = bridge::run(&config, &mut recorder, async {
                stopped.await.ok();
            })
            .await;
            // The recording is complete once the recorder is gone.
            drop(recorder);
            counts.unwrap()
        });
        RunningBridge { stop, task }
    }

    /// Stops the bridge and returns what it counted; the recording is then complete.
    async fn stop(self) -> bridge::Counts {
        self.stop.send(()).unwrap();
        within("bridge stops", self.task).await.unwrap()
    }
}

fn pose(uav: &UavId, t_s: i64) -> Pose {
    Pose {
        uav: uav.clone(),
        time: CommonTime::from_nanos(1_700_000_000_000_000_000 + t_s * 1_000_000_000),
        position: Enu::new(t_s as f64, 5.0, 55.0),
        orientation: Quaternion::IDENTITY,
        velocity: Enu::new(1.0, 0.0, 0.0),
        fix: FixKind::Rtk,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_records_good_samples_and_counts_bad_ones() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let file = std::env::temp_dir().join(format!("ultraspot-viz-bridge-{}.rrd", std::process::id()));
    let config = BridgeConfig {
        mode: Some("peer".into()),
        listen: vec![endpoint.clone()],
        multicast_scouting: false,
        ..BridgeConfig::default()
    };
    let bridge = RunningBridge::start(config, &file);

    let swarm = within("open the publisher", zenoh::open(peer_config(None, Some(&endpoint)))).await.unwrap();
    within("meet the bridge", async {
        while swarm.info().peers_zid().await.next().is_none() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    // Let the bridge's subscription reach this peer before publishing.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let keys = Keys::default();
    let (a, b) = (UavId::new("a").unwrap(), UavId::new("b").unwrap());
    let spot = SpotAnnouncement {
        owner: a.clone(),
        spot: SpotId::new("s1").unwrap(),
        epoch: 1,
        beam_origin: Enu::new(0.0, 0.0, 50.0),
        centre: Enu::new(0.0, 5.0, 55.0),
        half_width_m: 0.9,
        half_depth_m: 1.0,
        valid_from: pose(&a, 0).time,
        valid_until: pose(&a, 100).time,
        withdrawn: false,
        transmitter_offset: None,
    };
    let token = within("declare liveliness", swarm.liveliness().declare_token(keys.alive(&b))).await.unwrap();
    let samples: Vec<(String, Vec<u8>, WireFormat)> = vec![
        (
            keys.key(&Topic::Pose { uav: a.clone() }),
            encode(&pose(&a, 0), WireFormat::Postcard).unwrap(),
            WireFormat::Postcard,
        ),
        (keys.spot(&a, &spot.spot), encode(&spot, WireFormat::Json).unwrap(), WireFormat::Json),
        (keys.pose(&b), encode(&pose(&b, -3), WireFormat::Postcard).unwrap(), WireFormat::Postcard),
        (keys.pose(&b), b"\x01not a pose".to_vec(), WireFormat::Postcard),
        (keys.pose(&b), encode(&pose(&b, 0), WireFormat::Json).unwrap(), WireFormat::Json),
    ];
    for (key, payload, format) in samples {
        within("put", swarm.put(key, payload).encoding(format.encoding())).await.unwrap();
    }
    within("put on an unknown key", swarm.put("swarm/b/velocity", "1.0")).await.unwrap();
    // Zenoh gives no delivery receipt: give the bridge a moment, then stop it.
    tokio::time::sleep(Duration::from_millis(500)).await;
    drop(token);
    let counts = bridge.stop().await;
    within("close the publisher", swarm.close()).await.unwrap();

    assert_eq!(counts.received, 6, "{counts}");
    assert_eq!(counts.logged, 4, "{counts}");
    assert_eq!(counts.bad_payloads, 1, "{counts}");
    assert_eq!(counts.bad_keys, 1, "{counts}");
    assert!(counts.liveliness >= 1, "{counts}");

    let contents = Contents::from_file(&file);
    std::fs::remove_file(&file).ok();
    assert_eq!(contents.count(&paths::uav(&a), "Transform3D:translation"), 1);
    assert_eq!(contents.count(&paths::uav(&b), "Transform3D:translation"), 2);
    // b is at east = 0 in its second pose: in the spot, which is redrawn active.
    assert_eq!(contents.count(&paths::spot(&spot.spot_ref()), "Ellipsoids3D:half_sizes"), 2);
    assert_eq!(contents.texts(&paths::spot_state(&spot.spot_ref())), ["announced", "active"]);
    assert_eq!(contents.texts(&paths::uav_state(&b))[0], "online");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_mtls_the_bridge_joins_as_an_operator_and_draws_signed_payloads() {
    use ultraspot_agent::security::keys::{self, KeySet, tls_files};
    use ultraspot_protocol::signed::{Signer, SigningKey, signed_encoding};

    let dir = std::env::temp_dir().join(format!("ultraspot-viz-keys-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (a, op) = (UavId::new("a").unwrap(), UavId::new("op").unwrap());
    keys::generate(&KeySet {
        out: dir.clone(),
        uavs: vec![a.clone()],
        operators: vec![op],
        router_hosts: vec![],
        listen_hosts: Default::default(),
        valid_days: 1,
        keys: Keys::default(),
        router_listen: vec![],
    })
    .unwrap();
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let mut router_config = zenoh::Config::from_file(dir.join("router.json5")).unwrap();
    router_config.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    let router = within("start the router", zenoh::open(router_config)).await.unwrap();

    let file = std::env::temp_dir().join(format!("ultraspot-viz-bridge-tls-{}.rrd", std::process::id()));
    let config = BridgeConfig {
        mode: Some("client".into()),
        connect: vec![endpoint.clone()],
        multicast_scouting: false,
        tls: Some(tls_files(&dir, "op")),
        ..BridgeConfig::default()
    };
    let bridge = RunningBridge::start(config, &file);

    let mut uav_config = zenoh::Config::default();
    let mut settings = vec![
        ("mode", "\"client\"".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("connect/endpoints", format!("[\"{endpoint}\"]")),
    ];
    settings.extend(tls_files(&dir, "a").zenoh_settings());
    for (key, value) in settings {
        uav_config.insert_json5(key, &value).unwrap();
    }
    let uav = within("open the UAV's session", zenoh::open(uav_config)).await.unwrap();
    // Let the bridge's subscription reach the router before publishing.
    tokio::time::sleep(Duration::from_secs(1)).await;
    // The bridge checks no signature: any key shows that envelopes are opened and drawn.
    let mut signer = Signer::new(SigningKey::from_seed(&[7; 32]), a.clone(), 1);
    let key = Keys::default().pose(&a);
    let sealed = signer.seal(&pose(&a, 0), &key, WireFormat::Postcard, pose(&a, 0).time).unwrap();
    within("put", uav.put(key, sealed).encoding(signed_encoding(WireFormat::Postcard))).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let counts = bridge.stop().await;
    within("close the UAV's session", uav.close()).await.unwrap();
    within("close the router", router.close()).await.unwrap();
    let _ = std::fs::remove_dir_all(&dir);

    assert_eq!((counts.received, counts.logged, counts.bad_payloads), (1, 1, 0), "{counts}");
    let contents = Contents::from_file(&file);
    std::fs::remove_file(&file).ok();
    assert_eq!(contents.count(&paths::uav(&a), "Transform3D:translation"), 1);
}
