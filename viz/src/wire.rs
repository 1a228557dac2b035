//! The wire messages the viewer draws, and how a Zenoh sample becomes one.

use ultraspot_protocol::signed::decode_unverified;
use ultraspot_protocol::{
    DecodeError, Estimate, Plan, Pose, SpotAnnouncement, Topic, TriggerEvent, WiWiSample,
};

/// Any message published under the swarm's key prefix (SPEC §4).
#[derive(Debug, Clone, PartialEq)]
pub enum WireMessage {
    Pose(Pose),
    WiWi(WiWiSample),
    Spot(SpotAnnouncement),
    Estimate(Estimate),
    /// A visitor's plan, with the window of each schedule it negotiates.
    Plan(Plan),
    Trigger(TriggerEvent),
}

impl WireMessage {
    /// Decodes the payload of a sample published on `topic`, in the format its Zenoh
    /// `encoding` names. `Ok(None)` for topics that carry no message (liveliness tokens, and
    /// the schedule queryable, whose requests and replies are queries a subscriber never gets)
    /// and for guidance and devices, which the viewer does not draw yet.
    ///
    /// Signed envelopes (`[signing]` on the agents) are opened without checking their
    /// signatures: the viewer only draws what the swarm says and acts on nothing, and it
    /// holds no roster.
    pub fn decode(topic: &Topic, payload: &[u8], encoding: &str) -> Result<Option<WireMessage>, DecodeError> {
        let message = match topic {
            Topic::Pose { .. } => WireMessage::Pose(decode_unverified(payload, encoding)?),
            Topic::WiWi { .. } => WireMessage::WiWi(decode_unverified(payload, encoding)?),
            Topic::Spot { .. } | Topic::AreaSpot { .. } => {
                WireMessage::Spot(decode_unverified(payload, encoding)?)
            }
            Topic::Estimate { .. } => WireMessage::Estimate(decode_unverified(payload, encoding)?),
            Topic::Plan { .. } => WireMessage::Plan(decode_unverified(payload, encoding)?),
            Topic::Trigger { .. } => WireMessage::Trigger(decode_unverified(payload, encoding)?),
            Topic::Schedule { .. } | Topic::Alive { .. } | Topic::Guidance { .. } | Topic::Devices { .. } => {
                return Ok(None);
            }
        };
        Ok(Some(message))
    }
}

#[cfg(test)]
mod tests {
    use ultraspot_protocol::signed::{Signer, SigningKey, signed_encoding};
    use ultraspot_protocol::time::NANOS_PER_SEC;
    use ultraspot_protocol::{CommonTime, Enu, FixKind, Keys, Quaternion, UavId, WireFormat, encode};

    use super::*;

    #[test]
    fn signed_and_plain_payloads_decode_to_the_same_message() {
        let pose = Pose {
            uav: UavId::new("a").unwrap(),
            time: CommonTime(1_767_225_600 * NANOS_PER_SEC),
            position: Enu::new(1.0, 2.0, 50.0),
            orientation: Quaternion::IDENTITY,
            velocity: Enu::new(1.0, 0.0, 0.0),
            fix: FixKind::Rtk,
        };
        let topic = Keys::default().parse("swarm/a/pose").unwrap();
        let format = WireFormat::Postcard;
        let mut signer = Signer::new(SigningKey::from_seed(&[7; 32]), pose.uav.clone(), 1);
        let sealed = signer.seal(&pose, "swarm/a/pose", format, pose.time).unwrap();
        let plain = encode(&pose, format).unwrap();
        let expected = Some(WireMessage::Pose(pose));
        assert_eq!(WireMessage::decode(&topic, &sealed, &signed_encoding(format)).unwrap(), expected);
        assert_eq!(WireMessage::decode(&topic, &plain, format.encoding()).unwrap(), expected);
        // An envelope announced as a plain message is not silently read as one.
        assert!(WireMessage::decode(&topic, &sealed, format.encoding()).is_err());
    }
}
