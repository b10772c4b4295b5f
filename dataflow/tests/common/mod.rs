//! Test operators, defined outside the crate as any user would.
#![allow(dead_code)]

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use psi_dataflow::{
    BoxError, BuildInfo, Bytes, Context, Instance, Message, Operator, OperatorDef, PortSpec,
    RawBytes, Registry, Shape, Source,
};
use serde::Deserialize;

/// What a `test.collect` sink saw: (input, stream, seq, body) in arrival order, and input ends.
#[derive(Clone, Debug, Default)]
pub struct Collected {
    pub messages: Vec<(String, String, u64, Bytes)>,
    pub ended: Vec<String>,
    pub finished: bool,
    /// The thread each message was handled on.
    pub threads: Vec<String>,
}

fn slots() -> &'static Mutex<HashMap<String, Collected>> {
    static S: OnceLock<Mutex<HashMap<String, Collected>>> = OnceLock::new();
    S.get_or_init(Default::default)
}

pub fn collected(slot: &str) -> Collected {
    slots()
        .lock()
        .unwrap()
        .get(slot)
        .cloned()
        .unwrap_or_default()
}

pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register::<Count>()
        .register::<Forever>()
        .register::<Pass>()
        .register::<Collect>()
        .register::<Collect2>()
        .register::<Fail>()
        .register::<Text>()
        .register::<BadBuild>();
    r
}

#[derive(Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CountConfig {
    pub count: u64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub size: usize,
}

/// `test.count`: `count` messages; body = seq (u64 LE) then `size` bytes from a seeded LCG.
pub struct Count;
impl OperatorDef for Count {
    const NAME: &'static str = "test.count";
    const SUMMARY: &'static str = "numbered messages";
    const SHAPE: Shape = Shape::Source;
    type Config = CountConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "numbered bytes")]
    }
    fn build(c: &CountConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Source(Box::new(CountSrc {
            count: c.count,
            seed: c.seed,
            size: c.size,
        })))
    }
}
struct CountSrc {
    count: u64,
    seed: u64,
    size: usize,
}
impl Source for CountSrc {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        let mut state = self.seed.wrapping_add(1);
        for i in 0..self.count {
            let mut body = i.to_le_bytes().to_vec();
            for _ in 0..self.size {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                body.push((state >> 56) as u8);
            }
            ctx.send("out", &RawBytes(body.into()))?;
            ctx.progress(i + 1, self.count);
        }
        Ok(())
    }
}

/// `test.forever`: sends until the run stops.
pub struct Forever;
impl OperatorDef for Forever {
    const NAME: &'static str = "test.forever";
    const SUMMARY: &'static str = "sends until stopped";
    const SHAPE: Shape = Shape::Source;
    type Config = psi_dataflow::NoConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "bytes")]
    }
    fn build(_: &psi_dataflow::NoConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Source(Box::new(ForeverSrc)))
    }
}
struct ForeverSrc;
impl Source for ForeverSrc {
    fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
        // Bounded anyway: at most 60 s of sending.
        let t = std::time::Instant::now();
        while !ctx.stopping() && t.elapsed() < Duration::from_secs(60) {
            ctx.send("out", &RawBytes(Bytes::from_static(b"tick")))?;
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }
}

#[derive(Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PassConfig {
    /// Sleep this long per message.
    pub delay_us: u64,
    /// Plus up to this much more, varying with the message (so pool workers finish out of order).
    pub jitter_us: u64,
}

/// `test.pass`: forwards every message (optionally slowly).
pub struct Pass;
impl OperatorDef for Pass {
    const NAME: &'static str = "test.pass";
    const SUMMARY: &'static str = "forwards";
    const SHAPE: Shape = Shape::Operator;
    type Config = PassConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("in", "bytes")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "the same bytes")]
    }
    fn build(c: &PassConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(PassOp {
            delay: Duration::from_micros(c.delay_us),
            jitter_us: c.jitter_us,
        })))
    }
}
struct PassOp {
    delay: Duration,
    jitter_us: u64,
}
impl Operator for PassOp {
    fn on_message(&mut self, _: &str, msg: &Message, ctx: &mut Context) -> Result<(), BoxError> {
        let jitter = Duration::from_micros(self.jitter_us * (msg.header.seq * 7919 % 11) / 10);
        if !(self.delay + jitter).is_zero() {
            std::thread::sleep(self.delay + jitter);
        }
        ctx.send_encoded("out", msg.body.clone())?;
        Ok(())
    }
}

#[derive(Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CollectConfig {
    pub slot: String,
    #[serde(default)]
    pub delay_us: u64,
}

/// `test.collect`: one input; records everything into a slot.
pub struct Collect;
impl OperatorDef for Collect {
    const NAME: &'static str = "test.collect";
    const SUMMARY: &'static str = "records";
    const SHAPE: Shape = Shape::Operator;
    type Config = CollectConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("in", "bytes")]
    }
    fn build(c: &CollectConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        slots()
            .lock()
            .unwrap()
            .insert(c.slot.clone(), Collected::default());
        Ok(Instance::Operator(Box::new(CollectOp {
            slot: c.slot.clone(),
            delay: Duration::from_micros(c.delay_us),
        })))
    }
}

/// `test.collect2`: two inputs `a` and `b`.
pub struct Collect2;
impl OperatorDef for Collect2 {
    const NAME: &'static str = "test.collect2";
    const SUMMARY: &'static str = "records two inputs";
    const SHAPE: Shape = Shape::Operator;
    type Config = CollectConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::of::<RawBytes>("a", "bytes"),
            PortSpec::of::<RawBytes>("b", "bytes"),
        ]
    }
    fn build(c: &CollectConfig, i: &BuildInfo) -> Result<Instance, BoxError> {
        Collect::build(c, i)
    }
}

struct CollectOp {
    slot: String,
    delay: Duration,
}
impl Operator for CollectOp {
    fn on_message(&mut self, input: &str, msg: &Message, _: &mut Context) -> Result<(), BoxError> {
        if !self.delay.is_zero() {
            std::thread::sleep(self.delay);
        }
        let mut s = slots().lock().unwrap();
        let c = s.get_mut(&self.slot).unwrap();
        assert!(
            !c.ended.iter().any(|e| e == input),
            "message on `{input}` after its end"
        );
        c.messages.push((
            input.into(),
            msg.header.stream.to_string(),
            msg.header.seq,
            msg.body.clone(),
        ));
        c.threads
            .push(std::thread::current().name().unwrap_or("").to_string());
        Ok(())
    }
    fn on_input_end(&mut self, input: &str, _: &mut Context) -> Result<(), BoxError> {
        slots()
            .lock()
            .unwrap()
            .get_mut(&self.slot)
            .unwrap()
            .ended
            .push(input.into());
        Ok(())
    }
    fn on_finish(&mut self, _: &mut Context) -> Result<(), BoxError> {
        slots()
            .lock()
            .unwrap()
            .get_mut(&self.slot)
            .unwrap()
            .finished = true;
        Ok(())
    }
}

#[derive(Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FailConfig {
    /// Fail on the message with this sequence number.
    pub at: u64,
    #[serde(default)]
    pub panic: bool,
}

/// `test.fail`: forwards, then fails (or panics) at message `at`.
pub struct Fail;
impl OperatorDef for Fail {
    const NAME: &'static str = "test.fail";
    const SUMMARY: &'static str = "fails on purpose";
    const SHAPE: Shape = Shape::Operator;
    type Config = FailConfig;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("in", "bytes")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "bytes")]
    }
    fn build(c: &FailConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Ok(Instance::Operator(Box::new(FailOp {
            at: c.at,
            panic: c.panic,
        })))
    }
}
struct FailOp {
    at: u64,
    panic: bool,
}
impl Operator for FailOp {
    fn on_message(&mut self, _: &str, msg: &Message, ctx: &mut Context) -> Result<(), BoxError> {
        if msg.header.seq == self.at {
            if self.panic {
                panic!("deliberate panic at {}", self.at);
            }
            return Err(format!("deliberate failure at {}", self.at).into());
        }
        ctx.send_encoded("out", msg.body.clone())?;
        Ok(())
    }
}

/// A JSON-free text payload, to test type mismatches.
#[derive(Debug)]
pub struct TextMsg(pub String);
impl psi_dataflow::Payload for TextMsg {
    const SCHEMA: &'static str = "test.Text";
    const ENCODING: &'static str = "x-utf8";
    fn schema() -> psi_dataflow::SchemaDef {
        psi_dataflow::SchemaDef {
            name: Self::SCHEMA,
            encoding: "",
            data: std::borrow::Cow::Borrowed(b""),
        }
    }
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(self.0.as_bytes());
    }
    fn decode(body: &Bytes) -> Result<Self, psi_dataflow::DecodeError> {
        Ok(TextMsg(String::from_utf8_lossy(body).into_owned()))
    }
}

/// `test.text`: emits one text message.
pub struct Text;
impl OperatorDef for Text {
    const NAME: &'static str = "test.text";
    const SUMMARY: &'static str = "one text";
    const SHAPE: Shape = Shape::Source;
    type Config = psi_dataflow::NoConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<TextMsg>("out", "text")]
    }
    fn build(_: &psi_dataflow::NoConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        struct S;
        impl Source for S {
            fn run(&mut self, ctx: &mut Context) -> Result<(), BoxError> {
                ctx.send("out", &TextMsg("hi".into()))?;
                Ok(())
            }
        }
        Ok(Instance::Source(Box::new(S)))
    }
}

/// `test.badbuild`: its build fails (a missing file, say).
pub struct BadBuild;
impl OperatorDef for BadBuild {
    const NAME: &'static str = "test.badbuild";
    const SUMMARY: &'static str = "cannot be built";
    const SHAPE: Shape = Shape::Source;
    type Config = psi_dataflow::NoConfig;
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::of::<RawBytes>("out", "bytes")]
    }
    fn build(_: &psi_dataflow::NoConfig, _: &BuildInfo) -> Result<Instance, BoxError> {
        Err("model file `weights.safetensors` not found".into())
    }
}

pub fn seq_of(body: &Bytes) -> u64 {
    u64::from_le_bytes(body[..8].try_into().unwrap())
}
