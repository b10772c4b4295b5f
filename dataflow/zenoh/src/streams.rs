//! Publishing streams on zenoh without a graph around them (`psi replay FILE` without
//! `--graph`): each stream goes out on its key exactly as a psi producer would send it —
//! body as payload, psi header as attachment, `delete` as end-of-stream — and announces its
//! node alive, so a `psi run --machine …` consumer of the same graph accepts it as its producer.

use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::qos::CongestionControl;

use super::{ZenohOverrides, err, session_config};
use crate::graph::ZenohSettings;
use crate::message::{HeaderTemplate, Message};
use crate::transport::TransportError;

/// One published stream.
struct Stream {
    key: String,
    publisher: zenoh::pubsub::Publisher<'static>,
    template: Option<HeaderTemplate>,
    /// What was published, for the end-of-stream.
    sent: crate::eos::Sent,
}

/// Streams published under keys the caller names.
pub struct StreamPublisher {
    session: zenoh::Session,
    streams: Vec<Stream>,
    tokens: Vec<(String, zenoh::liveliness::LivelinessToken)>,
    /// This publisher's incarnation (a recording replays the same way every time).
    producer: crate::incarnation::Producer,
}

/// `(<namespace>/<graph>, node, output)` of a stream key `<namespace…>/<graph>/<node>/<output>`.
pub fn split_key(key: &str) -> Option<(&str, &str, &str)> {
    let (rest, output) = key.rsplit_once('/')?;
    let (base, node) = rest.rsplit_once('/')?;
    base.contains('/').then_some((base, node, output))
}

impl StreamPublisher {
    /// Open a session with the endpoints of `settings`, replaced by `overrides` (multicast
    /// scouting off, as for every psi session).
    pub fn open(
        settings: &ZenohSettings,
        overrides: &ZenohOverrides,
    ) -> Result<StreamPublisher, TransportError> {
        let config = session_config(settings, overrides, std::path::Path::new("."))?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| err(format!("cannot open a zenoh session: {e}")))?;
        Ok(StreamPublisher {
            session,
            streams: Vec::new(),
            tokens: Vec::new(),
            producer: crate::incarnation::Producer {
                incarnation: crate::incarnation::new_incarnation(),
                replayable: true,
            },
        })
    }

    /// Declare a stream on `key` (`<namespace…>/<graph>/<node>/<output>`) and announce its node
    /// alive; returns its index for [`StreamPublisher::put`].
    pub fn declare(&mut self, key: &str) -> Result<usize, TransportError> {
        let (base, node, _) = split_key(key).ok_or_else(|| {
            err(format!(
                "`{key}` is not a stream key (<namespace>/<graph>/<node>/<output>)"
            ))
        })?;
        let alive = format!("{base}/_psi/alive/{node}");
        let announced = crate::incarnation::token_key(base, node, self.producer.incarnation);
        for key in [alive, announced] {
            if !self.tokens.iter().any(|(k, _)| *k == key) {
                let t = self
                    .session
                    .liveliness()
                    .declare_token(key.clone())
                    .wait()
                    .map_err(|e| err(format!("liveliness `{key}`: {e}")))?;
                self.tokens.push((key, t));
            }
        }
        let publisher = self
            .session
            .declare_publisher(key.to_string())
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| err(format!("cannot publish `{key}`: {e}")))?;
        self.streams.push(Stream {
            key: key.to_string(),
            publisher,
            template: None,
            sent: Default::default(),
        });
        Ok(self.streams.len() - 1)
    }

    /// Whether some psi consumer has declared itself ready for stream `key` (it declares that
    /// after all of its process's subscriptions exist).
    fn psi_ready(&self, key: &str) -> bool {
        let Some((base, node, output)) = split_key(key) else {
            return false;
        };
        let Ok(replies) = self
            .session
            .liveliness()
            .get(format!("{base}/_psi/ready/*/*/{node}/{output}"))
            .timeout(Duration::from_millis(300))
            .wait()
        else {
            return false;
        };
        let mut any = false;
        while let Ok(r) = replies.recv() {
            any |= r.result().is_ok();
        }
        any
    }

    /// Wait until every stream has a subscriber; on timeout, the keys that have none.
    ///
    /// A matching subscriber is not enough for a psi consumer process, which subscribes once
    /// per input reading the stream: the stream waits (up to `grace` after its first
    /// subscriber) for that process's readiness token, so no input of it misses the start.
    /// Plain zenoh subscribers have no token and get the stream after `grace`.
    pub fn wait_for_subscribers(&self, timeout: Duration) -> Result<(), Vec<String>> {
        self.wait_matching(timeout)?;
        let grace = Instant::now() + Duration::from_secs(2);
        for s in &self.streams {
            while !self.psi_ready(&s.key) && Instant::now() < grace {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        Ok(())
    }

    fn wait_matching(&self, timeout: Duration) -> Result<(), Vec<String>> {
        let deadline = Instant::now() + timeout;
        loop {
            let missing: Vec<String> = self
                .streams
                .iter()
                .filter(|s| {
                    !s.publisher
                        .matching_status()
                        .wait()
                        .map(|m| m.matching())
                        .unwrap_or(false)
                })
                .map(|s| s.key.clone())
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(missing);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Publish `msg` on stream `i`.
    pub fn put(&mut self, i: usize, msg: &Message) -> Result<(), TransportError> {
        let extension = self.producer.encode();
        let s = &mut self.streams[i];
        s.sent.record(msg.header.seq);
        let header = match &s.template {
            Some(t) if t.fits(&msg.header) => t.encode(&msg.header),
            _ => s
                .template
                .insert(
                    HeaderTemplate::with_extension(&msg.header, &extension)
                        .map_err(|e| err(format!("cannot publish on `{}`: {e}", s.key)))?,
                )
                .encode(&msg.header),
        };
        s.publisher
            .put(msg.body.clone())
            .attachment(header)
            .wait()
            .map_err(|e| err(format!("cannot publish on `{}`: {e}", s.key)))
    }

    /// End every stream, then wait (at most `linger`) until the psi consumers of each have
    /// confirmed its end (their readiness tokens are withdrawn).
    pub fn finish(self, linger: Duration) {
        for s in &self.streams {
            if let Err(e) = s
                .publisher
                .delete()
                .attachment(s.sent.end(self.producer.incarnation).encode())
                .wait()
            {
                tracing::warn!("could not send end-of-stream on `{}`: {e}", s.key);
            }
        }
        let deadline = Instant::now() + linger;
        let ready: Vec<String> = self
            .streams
            .iter()
            .filter_map(|s| {
                split_key(&s.key)
                    .map(|(base, node, output)| format!("{base}/_psi/ready/*/*/{node}/{output}"))
            })
            .collect();
        while Instant::now() < deadline {
            let waiting = ready.iter().any(|k| {
                self.session
                    .liveliness()
                    .get(k.as_str())
                    .timeout(Duration::from_millis(300))
                    .wait()
                    .map(|replies| {
                        let mut any = false;
                        while let Ok(r) = replies.recv() {
                            any |= r.result().is_ok();
                        }
                        any
                    })
                    .unwrap_or(false)
            });
            if !waiting {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        drop(self.tokens);
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::split_key;

    #[test]
    fn stream_keys_split_into_base_node_output() {
        assert_eq!(
            split_key("psi/lab1/g/demos/tracks"),
            Some(("psi/lab1/g", "demos", "tracks"))
        );
        assert_eq!(
            split_key("psi/g/demos/tracks"),
            Some(("psi/g", "demos", "tracks"))
        );
        assert_eq!(split_key("g/demos/tracks"), None);
    }
}
