//! The wire messages the viewer draws, and how a Zenoh sample becomes one.

use ultraspot_protocol::codec::decode_with_encoding;
use ultraspot_protocol::{
    DecodeError, Estimate, Plan, Pose, ScheduleReply, ScheduleRequest, SpotAnnouncement, Topic, TriggerEvent,
    WiWiSample,
};

/// Any message published under the swarm's key prefix (SPEC §4).
#[derive(Debug, Clone, PartialEq)]
pub enum WireMessage {
    Pose(Pose),
    WiWi(WiWiSample),
    Spot(SpotAnnouncement),
    Estimate(Estimate),
    Plan(Plan),
    ScheduleRequest(ScheduleRequest),
    ScheduleReply(ScheduleReply),
    Trigger(TriggerEvent),
}

impl WireMessage {
    /// Decodes the payload of a sample published on `topic`, in the format its Zenoh
    /// `encoding` names. `Ok(None)` for topics that carry no message (liveliness tokens) and
    /// for guidance, which the viewer does not draw yet.
    ///
    /// The schedule key carries both directions of the negotiation when agents publish it
    /// for observers, so a payload there is tried as a request first, then as a reply.
    pub fn decode(topic: &Topic, payload: &[u8], encoding: &str) -> Result<Option<WireMessage>, DecodeError> {
        let message = match topic {
            Topic::Pose { .. } => WireMessage::Pose(decode_with_encoding(payload, encoding)?),
            Topic::WiWi { .. } => WireMessage::WiWi(decode_with_encoding(payload, encoding)?),
            Topic::Spot { .. } => WireMessage::Spot(decode_with_encoding(payload, encoding)?),
            Topic::Estimate { .. } => WireMessage::Estimate(decode_with_encoding(payload, encoding)?),
            Topic::Plan { .. } => WireMessage::Plan(decode_with_encoding(payload, encoding)?),
            Topic::Trigger { .. } => WireMessage::Trigger(decode_with_encoding(payload, encoding)?),
            Topic::Schedule { .. } => match decode_with_encoding(payload, encoding) {
                Ok(request) => WireMessage::ScheduleRequest(request),
                Err(_) => WireMessage::ScheduleReply(decode_with_encoding(payload, encoding)?),
            },
            Topic::Alive { .. } | Topic::Guidance { .. } => return Ok(None),
        };
        Ok(Some(message))
    }
}
