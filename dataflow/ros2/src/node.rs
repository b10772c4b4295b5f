//! A ROS 2 node on zenoh: a session, the node's liveliness token, publishers and subscriptions
//! that ROS 2 nodes running `rmw_zenoh_cpp` see and match (`ros2 node list`, `ros2 topic
//! list` show them).

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

use zenoh::Wait;

use crate::attachment::Attachment;
use crate::names::{self, Distro, MessageType, NodeName};

/// What can go wrong on the ROS 2 side.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS 2 node `{node}`: {reason}")]
    Zenoh { node: String, reason: String },
    #[error("ROS 2 config: {0}")]
    Config(String),
}

/// Where and who the node is.
#[derive(Clone, Debug, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct NodeConfig {
    /// zenoh endpoints to connect to: the ROS 2 machine's `rmw_zenohd` router
    /// (`tcp/<host>:7447`). No scouting: peers are found by these endpoints only.
    pub connect: Vec<String>,
    /// Endpoints to listen on (none by default).
    pub listen: Vec<String>,
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The node's namespace (`/` for none).
    pub namespace: String,
    /// The node's name, as `ros2 node list` shows it.
    pub name: String,
    /// `jazzy` (and later: RIHS01 type hashes) or `humble`.
    pub distro: Distro,
}

impl Default for NodeConfig {
    fn default() -> NodeConfig {
        NodeConfig {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: Vec::new(),
            domain_id: 0,
            namespace: "/".into(),
            name: "psi".into(),
            distro: Distro::Jazzy,
        }
    }
}

impl NodeConfig {
    pub fn validate(&self) -> Result<(), Ros2Error> {
        let bad = |s: String| Err(Ros2Error::Config(s));
        if self.connect.is_empty() && self.listen.is_empty() {
            return bad("`connect` or `listen` must name an endpoint (scouting is off)".into());
        }
        for ep in self.connect.iter().chain(&self.listen) {
            if let Err(e) = psi_dataflow::graph::check_endpoint(ep) {
                return bad(format!("endpoint `{ep}`: {e}"));
            }
        }
        if self.domain_id > 232 {
            return bad(format!("`domain_id` {} is over 232", self.domain_id));
        }
        let ok = |s: &str| {
            !s.is_empty()
                && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !s.starts_with(|c: char| c.is_ascii_digit())
        };
        if !ok(&self.name) {
            return bad(format!(
                "node name `{}`: letters, digits and `_`, not starting with a digit",
                self.name
            ));
        }
        if !self.namespace.starts_with('/')
            || self.namespace[1..]
                .split('/')
                .any(|p| !p.is_empty() && !ok(p))
        {
            return bad(format!(
                "namespace `{}` is not a ROS namespace",
                self.namespace
            ));
        }
        Ok(())
    }
}

/// A live node.
pub struct Ros2Node {
    session: zenoh::Session,
    name: NodeName,
    distro: Distro,
    namespace: String,
    next_id: AtomicU64,
    _token: zenoh::liveliness::LivelinessToken,
}

/// A received sample.
#[derive(Clone, Debug)]
pub struct Received {
    pub key: String,
    pub payload: Vec<u8>,
    /// `None` when the sample came without a valid rmw_zenoh attachment.
    pub attachment: Option<Attachment>,
}

/// A publisher on one topic.
pub struct Publisher {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: AtomicI64,
    pub key: String,
    pub token: String,
    _token: zenoh::liveliness::LivelinessToken,
}

/// A subscription (dropping it unsubscribes).
pub struct Subscription {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    pub key: String,
    _token: zenoh::liveliness::LivelinessToken,
}

fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

impl Ros2Node {
    /// Open a session and announce the node.
    pub fn open(c: &NodeConfig) -> Result<Ros2Node, Ros2Error> {
        c.validate()?;
        let fail = |reason: String| Ros2Error::Zenoh {
            node: c.name.clone(),
            reason,
        };
        let mut config = zenoh::Config::default();
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        for (key, value) in [
            ("mode", "\"peer\"".to_string()),
            ("connect/endpoints", json(&c.connect)),
            ("listen/endpoints", json(&c.listen)),
            // Never multicast; peers come from the endpoints alone.
            ("scouting/multicast/enabled", "false".into()),
            ("scouting/gossip/enabled", "false".into()),
            ("open/return_conditions/connect_scouted", "false".into()),
        ] {
            config
                .insert_json5(key, &value)
                .map_err(|e| fail(format!("zenoh config `{key}`: {e}")))?;
        }
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| fail(format!("cannot open a zenoh session: {e}")))?;
        let name = NodeName {
            domain: c.domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: c.namespace.clone(),
            name: c.name.clone(),
        };
        let token = session
            .liveliness()
            .declare_token(name.node_token())
            .wait()
            .map_err(|e| fail(format!("cannot announce the node: {e}")))?;
        Ok(Ros2Node {
            session,
            name,
            distro: c.distro,
            namespace: c.namespace.clone(),
            next_id: AtomicU64::new(1),
            _token: token,
        })
    }

    fn fail(&self, reason: String) -> Ros2Error {
        Ros2Error::Zenoh {
            node: self.name.name.clone(),
            reason,
        }
    }

    /// A publisher of `ty` on `topic` (relative to the node's namespace unless absolute),
    /// reliable, volatile, keep-last `depth`.
    pub fn publisher(
        &self,
        topic: &str,
        ty: &MessageType,
        depth: u32,
    ) -> Result<Publisher, Ros2Error> {
        let topic = names::qualified(&self.namespace, topic);
        let key = names::data_key(self.name.domain, &topic, ty, self.distro);
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let token = self.name.entity_token(
            id,
            "MP",
            &topic,
            ty,
            self.distro,
            &names::qos_keep_last(depth),
        );
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .wait()
            .map_err(|e| self.fail(format!("cannot publish `{topic}`: {e}")))?;
        let live = self
            .session
            .liveliness()
            .declare_token(token.clone())
            .wait()
            .map_err(|e| self.fail(format!("cannot announce the publisher of `{topic}`: {e}")))?;
        Ok(Publisher {
            publisher,
            gid: names::gid(&token),
            sequence: AtomicI64::new(1),
            key,
            token,
            _token: live,
        })
    }

    /// A subscription to `ty` on `topic`; `f` gets every sample, on zenoh's thread.
    pub fn subscribe(
        &self,
        topic: &str,
        ty: &MessageType,
        depth: u32,
        f: impl Fn(Received) + Send + Sync + 'static,
    ) -> Result<Subscription, Ros2Error> {
        let topic = names::qualified(&self.namespace, topic);
        let key = names::data_key(self.name.domain, &topic, ty, self.distro);
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let token = self.name.entity_token(
            id,
            "MS",
            &topic,
            ty,
            self.distro,
            &names::qos_keep_last(depth),
        );
        let f = Arc::new(f);
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let attachment = sample
                    .attachment()
                    .and_then(|a| Attachment::decode(&a.to_bytes()).ok());
                f(Received {
                    key: sample.key_expr().to_string(),
                    payload: sample.payload().to_bytes().into_owned(),
                    attachment,
                });
            })
            .wait()
            .map_err(|e| self.fail(format!("cannot subscribe to `{topic}`: {e}")))?;
        let live = self
            .session
            .liveliness()
            .declare_token(token)
            .wait()
            .map_err(|e| {
                self.fail(format!(
                    "cannot announce the subscription to `{topic}`: {e}"
                ))
            })?;
        Ok(Subscription {
            _subscriber: subscriber,
            key,
            _token: live,
        })
    }
}

impl Publisher {
    /// Publish one CDR message (with its encapsulation header), with rmw_zenoh's attachment.
    pub fn put(&self, cdr: Vec<u8>) -> Result<(), Ros2Error> {
        let a = Attachment {
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed),
            source_timestamp_ns: now_ns(),
            gid: self.gid,
        };
        self.publisher
            .put(cdr)
            .attachment(a.encode().to_vec())
            .wait()
            .map_err(|e| Ros2Error::Zenoh {
                node: self.key.clone(),
                reason: format!("cannot publish: {e}"),
            })
    }
}
