//! The autopilot over MAVLink 2: poses in, guidance out.
//!
//! ```text
//!  PX4 / ArduPilot ──UDP or serial──► io::MavlinkLink ──bytes──► Autopilot (sans I/O) ──► Pose
//!                  ◄─────────────────                 ◄─frames──  heartbeat, TIMESYNC,
//!                                                                 setpoints from Guidance
//! ```
//!
//! - [`frame`]: MAVLink 2 framing and signing with every rejected frame counted.
//! - [`boot_clock`]: the autopilot's boot-time stamps on the common clock (TIMESYNC, or
//!   SYSTEM_TIME until the autopilot answers one).
//! - [`convert`]: NED/FRD to ENU/FLU, geodetic to the swarm's frame, guidance to a
//!   SET_POSITION_TARGET_LOCAL_NED.
//! - [`autopilot`]: the link's state machine, fed bytes and guidance, polled for poses and
//!   frames.
//! - [`io`]: the UDP socket or serial port around it, as a [`crate::source::Source`] of poses.
//!
//! Only the common message set is compiled in: the messages used here are common to PX4 and
//! ArduPilot, and autopilot-specific ones are skipped (and counted) unread.

pub mod autopilot;
pub mod boot_clock;
pub mod convert;
pub mod frame;
pub mod io;

pub use autopilot::{Autopilot, AutopilotConfig, AutopilotCounters, PositionSource};
pub use frame::{FrameCounters, Signing};
pub use io::{Endpoint, MavlinkLink};

/// The link's security settings: what `agent.toml` refuses, and what `Debug` leaves out.
#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use ultraspot_protocol::signed::{Signer, SigningKey};

    use super::*;
    use crate::config::{AgentConfig, Overrides};

    const KEY_HEX: &str = "5c0e6f3a9d2b7e4f1a8c3b6d9e2f5a7c0b4d8e1f3a6c9b2e5d7f0a3c6e9b1d4f";

    /// An agent on an autopilot and nothing else; `mavlink` and `extra` go into its tables.
    fn text(mavlink: &str, extra: &str) -> String {
        format!(
            "uav = \"b\"\n\n[route]\nwaypoints = [[-50, 5, 55], [50, 5, 55]]\nspeed_m_s = 1.0\n\n\
             [source.serial]\nports = []\n\n[mavlink]\nendpoint = \"udpin:127.0.0.1:14540\"\n{mavlink}\n{extra}"
        )
    }

    fn parse(text: &str) -> Result<AgentConfig, String> {
        AgentConfig::parse(text, "agent.toml", &Overrides::default()).map_err(|e| e.to_string())
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ultraspot-mavlink-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[cfg(unix)]
    fn write(path: &Path, contents: &str, mode: u32) {
        use std::os::unix::fs::PermissionsExt;
        std::fs::write(path, contents).unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[test]
    fn setpoints_need_a_signing_key_unless_a_bench_setup_says_otherwise() {
        let send = "[guidance]\nsend_to_autopilot = true\n";
        let refused = parse(&text("", send)).map(|_| ());
        // Line 14 is `send_to_autopilot = true`.
        assert_eq!(
            refused,
            Err("agent.toml:14: guidance.send_to_autopilot: setpoints need a signed MAVLink link: set \
                 mavlink.signing_key_file (the autopilot's signing key, 64 hex digits), or \
                 mavlink.allow_unsigned_setpoints = true on a bench setup only"
                .into())
        );
        let bench = parse(&text("allow_unsigned_setpoints = true", send)).unwrap_or_else(|e| panic!("{e}"));
        assert!(bench.guidance.send_to_autopilot);
        let signed = parse(&text("signing_key_file = \"mavlink.key\"", send));
        assert!(signed.is_ok(), "{signed:?}");
        // Not sending: nothing to refuse, and the opt-in is off by default.
        let listening = parse(&text("", "")).unwrap_or_else(|e| panic!("{e}"));
        assert!(!listening.mavlink.is_some_and(|m| m.allow_unsigned_setpoints));
    }

    #[test]
    fn a_signed_link_rejects_unsigned_frames_and_an_unsigned_one_sends_no_setpoints_by_default() {
        let key = frame::Signing::parse_key(KEY_HEX).unwrap();
        let header = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: 0 };
        let message = mavlink::dialects::common::MavMessage::HEARTBEAT(Default::default());
        let now = ultraspot_protocol::CommonTime(1_700_000_000_000_000_000);
        let unsigned = frame::Framer::new(None).encode(header, &message, now);
        let mut signed = frame::Framer::new(Some(Signing::new(key, 0)));
        signed.push(&unsigned);
        assert_eq!(signed.next_frame(now), None);
        assert_eq!((signed.counters().frames, signed.counters().unsigned), (0, 1));
        assert!(signed.signs());
        let guidance = parse(&text("", "")).unwrap_or_else(|e| panic!("{e}")).guidance;
        assert!(!guidance.send_to_autopilot, "setpoints are never sent unless asked for");
    }

    #[cfg(unix)]
    #[test]
    fn private_key_files_open_to_others_are_refused_with_the_chmod_that_fixes_them() {
        let dir = temp_dir("key-modes");
        let (config, key) = (dir.join("agent.toml"), dir.join("mavlink.key"));
        std::fs::write(&config, text("signing_key_file = \"mavlink.key\"", "")).unwrap();
        let load =
            || AgentConfig::load(&config, &Overrides::default()).map(|_| ()).map_err(|e| e.to_string());
        for mode in [0o644, 0o640, 0o604, 0o660] {
            write(&key, KEY_HEX, mode);
            let message = load().unwrap_err();
            let expected = format!(
                "{}:12: mavlink.signing_key_file: {} is a private key open to its group or others (mode {mode:03o}): \
                 chmod 600 {}",
                config.display(),
                key.display(),
                key.display()
            );
            assert_eq!(message, expected);
        }
        write(&key, KEY_HEX, 0o600);
        assert_eq!(load(), Ok(()));
        write(&key, KEY_HEX, 0o400);
        assert_eq!(load(), Ok(()));

        // The TLS key and the payload signing key too; certificates and the roster are public.
        let tables = "[tls]\nca = \"ca.pem\"\ncertificate = \"cert.pem\"\nprivate_key = \"key.pem\"\n\n\
                      [signing]\nkey = \"signing.pem\"\nroster = \"roster.toml\"\n";
        std::fs::write(&config, text("", tables)).unwrap();
        for public in ["ca.pem", "cert.pem", "roster.toml"] {
            write(&dir.join(public), "", 0o644);
        }
        for (private, field) in [("key.pem", "tls.private_key"), ("signing.pem", "signing.key")] {
            write(&dir.join("key.pem"), "", 0o600);
            write(&dir.join("signing.pem"), "", 0o600);
            write(&dir.join(private), "", 0o644);
            let message = load().unwrap_err();
            let fix = format!("chmod 600 {}", dir.join(private).display());
            assert!(message.contains(&format!(" {field}: ")) && message.ends_with(&fix), "{message}");
        }
        write(&dir.join("signing.pem"), "", 0o600);
        assert_eq!(load(), Ok(()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn no_key_material_in_debug_output() {
        let key = frame::Signing::parse_key(KEY_HEX).unwrap();
        let decimal = format!("{key:?}");
        let decimal = decimal.trim_matches(['[', ']']);
        let config = AutopilotConfig {
            uav: "b".parse().unwrap(),
            system_id: 1,
            autopilot_component: 1,
            component_id: 191,
            position: PositionSource::Global { origin: None },
            signing: Some(Signing::new(key, 0)),
            timesync_interval_ns: 1_000_000_000,
            send_guidance: true,
        };
        let framer = frame::Framer::new(config.signing.clone());
        for debug in [format!("{config:?}"), format!("{framer:?}"), format!("{:#?}", config.signing)] {
            assert!(debug.contains("<redacted>"), "{debug}");
            assert!(!debug.to_lowercase().contains(KEY_HEX) && !debug.contains(decimal), "{debug}");
            assert!(!debug.contains(&format!("{}, {}", key[0], key[1])), "{debug}");
        }

        // The payload signing key shows its public half only, also inside a signer.
        let seed: [u8; 32] = key;
        let signing_key = SigningKey::from_seed(&seed);
        let public = signing_key.public_key().to_string();
        let signer = Signer::new(SigningKey::from_seed(&seed), "b".parse().unwrap(), 0);
        for debug in [format!("{signing_key:?}"), format!("{signer:?}")] {
            assert!(debug.contains(&public), "{debug}");
            assert!(!debug.to_lowercase().contains(KEY_HEX) && !debug.contains(decimal), "{debug}");
        }
    }
}
