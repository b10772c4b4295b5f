//! rmw_zenoh's names: the data key of a topic, the liveliness token of a node, publisher or
//! subscription, the type names and type hashes, and the QoS string.
//!
//! * Data key: `<domain>/<topic without its leading and trailing />/<pkg>::msg::dds_::<Name>_/<hash>`,
//!   e.g. `0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e…`. Subscribers match
//!   it exactly: a different type hash is no communication.
//! * Tokens: `@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node>`, and
//!   for a publisher (`MP`) or subscription (`MS`) `…/<entity id>/MP/<enclave>/<namespace>/<node>/
//!   <topic>/<type>/<hash>/<qos>`, every `/` inside a component written `%` (`/` alone: `%`).
//! * Type hashes: REP 2011's RIHS01 (SHA-256 of the type description) since Jazzy; Humble's
//!   rmw_zenoh writes `TypeHashNotSupported` in their place.
//!
//! Sources: rmw_zenoh_cpp's `docs/design.md` and `liveliness_utils.cpp` (0.2.x, Jazzy; 0.1.x,
//! Humble); the hashes are the rosidl Jazzy generator's over `common_interfaces` (jazzy), as
//! installed ROS ships them in `share/<pkg>/msg/<Type>.json`.

/// Which ROS 2 distribution's rmw_zenoh to speak with (they do not match each other).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Distro {
    /// Jazzy and later: RIHS01 type hashes.
    #[default]
    Jazzy,
    /// Humble: `TypeHashNotSupported`.
    Humble,
}

/// A message type as rmw_zenoh names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageType {
    /// `pkg/msg/Name`.
    pub name: &'static str,
    /// REP 2011's RIHS01 hash (Jazzy).
    pub hash: &'static str,
}

impl MessageType {
    /// `pkg::msg::dds_::Name_`, the type name in keys and tokens.
    pub fn dds_name(&self) -> String {
        let mut parts = self.name.split('/');
        let (pkg, kind, name) = (
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or("msg"),
            parts.next().unwrap_or_default(),
        );
        format!("{pkg}::{kind}::dds_::{name}_")
    }

    pub fn hash_for(&self, distro: Distro) -> &'static str {
        match distro {
            Distro::Jazzy => self.hash,
            Distro::Humble => "TypeHashNotSupported",
        }
    }
}

pub const JOINT_TRAJECTORY: MessageType = MessageType {
    name: "trajectory_msgs/msg/JointTrajectory",
    hash: "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
};
pub const JOINT_STATE: MessageType = MessageType {
    name: "sensor_msgs/msg/JointState",
    hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
};
pub const IMAGE: MessageType = MessageType {
    name: "sensor_msgs/msg/Image",
    hash: "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
};
pub const COMPRESSED_IMAGE: MessageType = MessageType {
    name: "sensor_msgs/msg/CompressedImage",
    hash: "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
};
pub const CAMERA_INFO: MessageType = MessageType {
    name: "sensor_msgs/msg/CameraInfo",
    hash: "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
};
pub const STRING: MessageType = MessageType {
    name: "std_msgs/msg/String",
    hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
};

/// A component of a token: `/` becomes `%` (an empty or root name is `%`).
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        return "%".into();
    }
    name.replace('/', "%")
}

/// A topic's fully qualified name (`/ns/topic`) from a name and a namespace; a name that
/// starts with `/` is absolute.
pub fn qualified(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        return topic.to_string();
    }
    let ns = namespace.trim_end_matches('/');
    format!("{ns}/{topic}")
}

/// The data key of a topic.
pub fn data_key(domain: u32, topic: &str, ty: &MessageType, distro: Distro) -> String {
    let t = topic.strip_prefix('/').unwrap_or(topic);
    let t = t.strip_suffix('/').unwrap_or(t);
    format!("{domain}/{t}/{}/{}", ty.dds_name(), ty.hash_for(distro))
}

/// The QoS string of a reliable, volatile, keep-last queue of `depth` (rmw_zenoh writes only
/// what differs from its defaults: reliable, volatile, keep-last 42, infinite durations).
pub fn qos_keep_last(depth: u32) -> String {
    let depth = if depth == 42 {
        String::new()
    } else {
        depth.to_string()
    };
    format!("::,{depth}:,:,:,,")
}

/// Who a token belongs to.
#[derive(Clone, Debug)]
pub struct NodeName {
    pub domain: u32,
    /// The session's zid (`session.zid().to_string()`).
    pub zid: String,
    pub node_id: u64,
    /// `/` for the root namespace.
    pub namespace: String,
    pub name: String,
}

impl NodeName {
    fn prefix(&self, entity: u64, kind: &str) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{entity}/{kind}/%/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            mangle(if self.namespace == "/" {
                ""
            } else {
                &self.namespace
            }),
            self.name
        )
    }

    /// The node's own token.
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, "NN")
    }

    /// A publisher's (`MP`) or subscription's (`MS`) token.
    pub fn entity_token(
        &self,
        entity: u64,
        kind: &str,
        topic: &str,
        ty: &MessageType,
        distro: Distro,
        qos: &str,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{qos}",
            self.prefix(entity, kind),
            mangle(topic),
            ty.dds_name(),
            ty.hash_for(distro)
        )
    }
}

/// rmw_zenoh's GID of an entity: XXH3-128 (seed 0) of its token, low half first.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_tokens_are_rmw_zenohs() {
        // docs/design.md's examples.
        assert_eq!(
            data_key(0, "/chatter", &STRING, Distro::Jazzy),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            data_key(0, "/robot1/chatter", &STRING, Distro::Humble),
            "0/robot1/chatter/std_msgs::msg::dds_::String_/TypeHashNotSupported"
        );
        let talker = NodeName {
            domain: 0,
            zid: "8b20917502ee955ac4476e0266340d5c".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "talker".into(),
        };
        let token = talker.entity_token(
            10,
            "MP",
            "/chatter",
            &STRING,
            Distro::Jazzy,
            &qos_keep_last(7),
        );
        assert_eq!(
            token,
            "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        assert_eq!(
            talker.node_token(),
            "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/0/NN/%/%/talker"
        );
        // The GID rmw_zenoh derives from that token (XXH3-128, as python xxhash computes it).
        let g: String = gid(&token).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(g, "eb85fa883b7846dc448a4501890ad062");
        assert_eq!(qos_keep_last(42), "::,:,:,:,,");
        assert_eq!(
            JOINT_TRAJECTORY.dds_name(),
            "trajectory_msgs::msg::dds_::JointTrajectory_"
        );
        assert_eq!(qualified("/arm", "joint_states"), "/arm/joint_states");
        assert_eq!(qualified("/", "/joint_states"), "/joint_states");
        assert_eq!(mangle("/robot1/chatter"), "%robot1%chatter");
    }
}
