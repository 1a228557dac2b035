//! The router's access control, generated from the roster (zenoh `access_control`).
//!
//! Subjects are matched by their TLS certificate's common name, so the router must run with
//! mutual TLS. Ingress (what a member sends to the router) is what is restricted:
//! - a UAV puts, deletes and holds liveliness tokens only under `<prefix>/<own id>/**`, and
//!   puts its spots under `<prefix>/@area/*/<own id>/*`; it declares and answers only its own
//!   `<prefix>/<own id>/schedule` queryable, may ask any UAV's schedule queryable, and may
//!   subscribe to everything under the prefix;
//! - an operator only subscribes (samples and liveliness).
//!
//! Egress (what the router forwards to members) is open under the prefix for every member: they
//! are authenticated, and reading is what the swarm is for. Everything else, and everyone
//! without a roster certificate, is denied.

use serde_json::{Value, json};
use ultraspot_protocol::Keys;
use ultraspot_protocol::keys::AREA_CHUNK;

use super::RosterFile;

/// Every kind of message zenoh's access control names.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];
const SUBSCRIBE: [&str; 3] = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"];
const OPERATORS: &str = "operators";

/// The `access_control` section of a router's zenoh configuration.
pub fn access_control(roster: &RosterFile, keys: &Keys) -> Value {
    let prefix = keys.prefix();
    let rule = |id: &str, messages: &[&str], flow: &str, key_exprs: &[String]| json!({ "id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs });
    // `**` does not reach into the verbatim `@area` chunk, which needs naming of its own.
    let everything = [format!("{prefix}/**"), format!("{prefix}/{AREA_CHUNK}/**")];
    let mut rules = vec![
        rule("subscribe", &SUBSCRIBE, "ingress", &everything),
        rule("receive", &ALL_MESSAGES, "egress", &everything),
        rule("ask-schedules", &["query"], "ingress", &[format!("{prefix}/*/schedule")]),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    // A revoked member gets no rules: the router denies it everything (regenerate the router's
    // configuration after a revocation; agents read the roster again on SIGHUP).
    for uav in roster.uavs.iter().filter(|m| !roster.revoked.contains(&m.id)) {
        let (publish, serve, subject) =
            (format!("publish-{}", uav.id), format!("serve-{}", uav.id), format!("uav-{}", uav.id));
        rules.push(rule(
            &publish,
            &["put", "delete", "liveliness_token"],
            "ingress",
            &[format!("{prefix}/{}/**", uav.id), format!("{prefix}/{AREA_CHUNK}/*/{}/*", uav.id)],
        ));
        rules.push(rule(&serve, &["declare_queryable", "reply"], "ingress", &[keys.schedule(&uav.id)]));
        subjects.push(json!({ "id": subject, "cert_common_names": [uav.id.as_str()] }));
        policies.push(json!({
            "rules": [publish, serve, "ask-schedules", "subscribe", "receive"],
            "subjects": [subject],
        }));
    }
    if !roster.operators.is_empty() {
        let names: Vec<&str> = roster.operators.iter().map(|m| m.id.as_str()).collect();
        subjects.push(json!({ "id": OPERATORS, "cert_common_names": names }));
        policies.push(json!({ "rules": ["subscribe", "receive"], "subjects": [OPERATORS] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The `access_control` section of an agent's zenoh configuration: the router's rules on what
/// peers send it, and everything from the swarm's router (`router` certificate), which has held
/// what it forwards to those rules already.
pub fn node_access_control(roster: &RosterFile, keys: &Keys) -> Value {
    let mut acl = access_control(roster, keys);
    let prefix = keys.prefix();
    let everything = [format!("{prefix}/**"), format!("{prefix}/{AREA_CHUNK}/**")];
    let (rule, subject) = ("from-router", "the-router");
    let push = |acl: &mut Value, section: &str, item: Value| {
        if let Some(list) = acl.get_mut(section).and_then(Value::as_array_mut) {
            list.push(item);
        }
    };
    push(
        &mut acl,
        "rules",
        json!({ "id": rule, "messages": ALL_MESSAGES, "flows": ["ingress"], "permission": "allow", "key_exprs": everything }),
    );
    push(&mut acl, "subjects", json!({ "id": subject, "cert_common_names": [super::keys::ROUTER_ID] }));
    push(&mut acl, "policies", json!({ "rules": [rule, "receive"], "subjects": [subject] }));
    acl
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::security::Member;

    fn member(id: &str) -> Member {
        Member { id: id.parse().unwrap(), public_key: "00".repeat(32) }
    }

    fn roster() -> RosterFile {
        RosterFile { uavs: vec![member("a"), member("b")], operators: vec![member("op")], revoked: vec![] }
    }

    /// The rules of the policy of `subject`, with their messages, flows and keys.
    fn granted(acl: &Value, subject: &str) -> Vec<(String, String, String)> {
        let policy =
            acl["policies"].as_array().unwrap().iter().find(|p| p["subjects"][0] == subject).unwrap();
        let mut out = Vec::new();
        for rule_id in policy["rules"].as_array().unwrap() {
            let rule = acl["rules"].as_array().unwrap().iter().find(|r| &r["id"] == rule_id).unwrap();
            for message in rule["messages"].as_array().unwrap() {
                for key_expr in rule["key_exprs"].as_array().unwrap() {
                    out.push((
                        message.as_str().unwrap().to_owned(),
                        rule["flows"][0].as_str().unwrap().to_owned(),
                        key_expr.as_str().unwrap().to_owned(),
                    ));
                }
            }
        }
        out
    }

    fn ingress(grants: &[(String, String, String)], message: &str) -> Vec<String> {
        grants.iter().filter(|(m, f, _)| m == message && f == "ingress").map(|(_, _, k)| k.clone()).collect()
    }

    #[test]
    fn a_uav_publishes_and_serves_only_under_its_own_id() {
        let acl = access_control(&roster(), &Keys::default());
        let b = granted(&acl, "uav-b");
        assert_eq!(ingress(&b, "put"), ["swarm/b/**", "swarm/@area/*/b/*"]);
        assert_eq!(ingress(&b, "liveliness_token"), ["swarm/b/**", "swarm/@area/*/b/*"]);
        assert_eq!(ingress(&b, "declare_queryable"), ["swarm/b/schedule"]);
        assert_eq!(ingress(&b, "reply"), ["swarm/b/schedule"]);
        assert_eq!(ingress(&b, "query"), ["swarm/*/schedule"]);
        assert_eq!(ingress(&b, "declare_subscriber"), ["swarm/**", "swarm/@area/**"]);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["subjects"][1], json!({ "id": "uav-b", "cert_common_names": ["b"] }));
    }

    #[test]
    fn operators_only_subscribe() {
        let acl = access_control(&roster(), &Keys::default());
        let op = granted(&acl, OPERATORS);
        let mut sent: Vec<&str> =
            op.iter().filter(|(_, f, _)| f == "ingress").map(|(m, _, _)| m.as_str()).collect();
        // One entry per key expression: under the prefix and under its areas.
        sent.dedup();
        assert_eq!(sent, SUBSCRIBE);
        assert_eq!(ingress(&op, "declare_subscriber"), ["swarm/**", "swarm/@area/**"]);
        assert_eq!(acl["subjects"][2], json!({ "id": "operators", "cert_common_names": ["op"] }));
    }

    #[test]
    fn an_agent_holds_members_to_the_same_rules_and_takes_what_the_router_forwards() {
        let acl = node_access_control(&roster(), &Keys::default());
        assert_eq!(granted(&acl, "uav-b"), granted(&access_control(&roster(), &Keys::default()), "uav-b"));
        let router = granted(&acl, "the-router");
        assert_eq!(ingress(&router, "put"), ["swarm/**", "swarm/@area/**"]);
        assert_eq!(ingress(&router, "reply"), ["swarm/**", "swarm/@area/**"]);
        let subject = acl["subjects"].as_array().unwrap().iter().find(|s| s["id"] == "the-router").unwrap();
        assert_eq!(subject["cert_common_names"], json!(["router"]));
    }

    #[test]
    fn a_revoked_member_gets_no_rules() {
        let revoked = RosterFile { revoked: vec!["b".parse().unwrap()], ..roster() };
        let acl = access_control(&revoked, &Keys::default());
        let subjects: Vec<&str> =
            acl["subjects"].as_array().unwrap().iter().filter_map(|s| s["id"].as_str()).collect();
        assert_eq!(subjects, ["uav-a", "operators"]);
    }

    #[test]
    fn the_configuration_is_one_zenoh_accepts() {
        let mut config = zenoh::Config::default();
        config
            .insert_json5(
                "access_control",
                &access_control(&roster(), &Keys::new("fleet").unwrap()).to_string(),
            )
            .unwrap();
        config
            .insert_json5(
                "access_control",
                &node_access_control(&roster(), &Keys::new("fleet").unwrap()).to_string(),
            )
            .unwrap();
    }
}
