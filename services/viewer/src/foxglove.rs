//! The Foxglove WebSocket protocol (`foxglove.websocket.v1`, as published in
//! `foxglove/ws-protocol` `docs/spec.md`), server side, the part a viewer needs: the server
//! tells a client what it is (`serverInfo`) and which channels it has (`advertise`); the
//! client `subscribe`s to channels by id (and `unsubscribe`s); each message of a subscribed
//! channel goes as a binary frame: opcode 0x01, the subscription id (`u32` LE), the log time
//! in ns (`u64` LE), the payload.

use serde_json::{Value, json};

/// The WebSocket subprotocol a client asks for and the server confirms.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

const MESSAGE_DATA: u8 = 0x01;

/// A channel as advertised.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    /// Its id.
    pub id: u32,
    /// Its topic.
    pub topic: String,
    /// Message encoding (`cdr`).
    pub encoding: &'static str,
    /// Schema name (`sensor_msgs/msg/PointCloud2`).
    pub schema_name: String,
    /// Schema text.
    pub schema: String,
    /// Schema encoding (`ros2msg`).
    pub schema_encoding: &'static str,
}

/// The `serverInfo` op.
pub fn server_info(name: &str, session_id: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {},
        "sessionId": session_id,
    })
    .to_string()
}

/// The `advertise` op for `channels`.
pub fn advertise(channels: &[ChannelInfo]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": c.encoding,
                "schemaName": c.schema_name,
                "schema": c.schema,
                "schemaEncoding": c.schema_encoding,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// The `status` op: a message the client shows (level 0 info, 1 warning, 2 error).
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

/// What a client asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClientOp {
    /// Subscriptions `(subscription id, channel id)`.
    Subscribe(Vec<(u32, u32)>),
    /// Subscription ids to end.
    Unsubscribe(Vec<u32>),
    /// An op this server does not offer (publishing, parameters, services): named.
    Unsupported(String),
}

/// Why a client's text was refused.
#[derive(Debug, PartialEq, Eq)]
pub struct BadOp(pub String);

fn u32_of(v: &Value, what: &str) -> Result<u32, BadOp> {
    v.as_u64()
        .and_then(|n| u32::try_from(n).ok())
        .ok_or_else(|| BadOp(format!("{what} is not a 32-bit id: {v}")))
}

/// Parses one text frame of a client.
pub fn parse_client(text: &str) -> Result<ClientOp, BadOp> {
    let v: Value = serde_json::from_str(text).map_err(|e| BadOp(format!("not JSON: {e}")))?;
    let op = v["op"].as_str().ok_or_else(|| BadOp("no op".into()))?;
    match op {
        "subscribe" => {
            let subs = v["subscriptions"]
                .as_array()
                .ok_or_else(|| BadOp("subscribe without subscriptions".into()))?;
            let mut out = Vec::with_capacity(subs.len());
            for s in subs {
                out.push((
                    u32_of(&s["id"], "id")?,
                    u32_of(&s["channelId"], "channelId")?,
                ));
            }
            Ok(ClientOp::Subscribe(out))
        }
        "unsubscribe" => {
            let ids = v["subscriptionIds"]
                .as_array()
                .ok_or_else(|| BadOp("unsubscribe without subscriptionIds".into()))?;
            let ids = ids
                .iter()
                .map(|i| u32_of(i, "subscription id"))
                .collect::<Result<_, _>>()?;
            Ok(ClientOp::Unsubscribe(ids))
        }
        other => Ok(ClientOp::Unsupported(other.to_owned())),
    }
}

/// A binary message frame.
pub fn message_frame(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_is_opcode_subscription_time_payload() {
        let f = message_frame(7, 0x0102_0304_0506_0708, b"ab");
        assert_eq!(f[0], 1);
        assert_eq!(&f[1..5], &7u32.to_le_bytes());
        assert_eq!(&f[5..13], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(&f[13..], b"ab");
    }

    #[test]
    fn client_ops_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_client(r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3}]}"#),
            Ok(ClientOp::Subscribe(vec![(0, 3)]))
        );
        assert_eq!(
            parse_client(r#"{"op":"unsubscribe","subscriptionIds":[0, 4]}"#),
            Ok(ClientOp::Unsubscribe(vec![0, 4]))
        );
        assert_eq!(
            parse_client(r#"{"op":"advertise","channels":[]}"#),
            Ok(ClientOp::Unsupported("advertise".into()))
        );
        for bad in [
            "{",
            r#"{"x":1}"#,
            r#"{"op":"subscribe"}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":3}]}"#,
            r#"{"op":"unsubscribe","subscriptionIds":["a"]}"#,
        ] {
            assert!(parse_client(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn advertise_names_each_channel_with_its_schema() {
        let text = advertise(&[ChannelInfo {
            id: 2,
            topic: "/t".into(),
            encoding: "cdr",
            schema_name: "std_msgs/msg/String".into(),
            schema: "string data\n".into(),
            schema_encoding: "ros2msg",
        }]);
        let v: Value = serde_json::from_str(&text).expect("json");
        assert_eq!(v["op"], "advertise");
        assert_eq!(v["channels"][0]["schemaName"], "std_msgs/msg/String");
        assert_eq!(v["channels"][0]["id"], 2);
    }
}
