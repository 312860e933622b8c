//! The envelope around every binary message: magic, protocol version, kind,
//! then the bincode 2 payload. Decoding checks size first and never panics:
//! a bad message becomes a [`DecodeError`] whose [`DecodeError::reason`] is
//! the counter name roles report in their metrics.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{CandidateReply, CandidateRequest, Control, ControlMsg, EpisodeMsg, Weights};

/// Version of this protocol; bumped on any incompatible message change.
pub const PROTOCOL_VERSION: u16 = 5;
const MAGIC: [u8; 2] = *b"QM";
const HEADER: usize = 5;

/// A message type with its envelope kind and size limit.
pub trait Message: Serialize + DeserializeOwned {
    /// Kind byte in the envelope.
    const KIND: u8;
    /// Largest accepted encoded size, bytes.
    const MAX_BYTES: usize;
    /// Checks beyond decoding (array lengths agree, ...).
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

/// `impl Message` for each message type: its kind byte, its size limit
/// and, where there is one, the check beyond decoding.
macro_rules! messages {
    ($($t:ty => $kind:literal, $max:expr $(, $validate:path)?;)*) => {$(
        impl Message for $t {
            const KIND: u8 = $kind;
            const MAX_BYTES: usize = $max;
            $(fn validate(&self) -> Result<(), String> {
                $validate(self)
            })?
        }
    )*};
}

messages! {
    // Pick-obstacle episodes are about 12 KB; leave room for longer tasks.
    EpisodeMsg => 1, 1 << 20, validate_episode;
    // Paper networks are about 2 MB per publication; 3 x 1024 hidden would be ~30 MB.
    Weights => 2, 64 << 20, validate_weights;
    CandidateRequest => 3, 4 << 20, validate_request;
    CandidateReply => 4, 4 << 20;
    ControlMsg => 5, 64 << 10;
    // A tap's test request, to the learner.
    Control => 6, 64 << 10;
}

/// A goal plan has one finite goal per seed, and at most 100,000 of them.
fn validate_weights(w: &Weights) -> Result<(), String> {
    let Some(plan) = &w.plan else { return Ok(()) };
    if plan.seeds.len() != plan.goals.len() || plan.seeds.len() > 100_000 {
        return Err(format!(
            "goal plan of {} seeds and {} goals: one goal per seed, at most 100,000",
            plan.seeds.len(),
            plan.goals.len()
        ));
    }
    if plan.goals.iter().flatten().any(|v| !v.is_finite()) {
        return Err("goal plan with a NaN or infinite goal".into());
    }
    Ok(())
}

/// An episode's arrays agree with its widths, and each source has a name.
fn validate_episode(m: &EpisodeMsg) -> Result<(), String> {
    let e = &m.episode;
    if !e.is_consistent() || e.len == 0 {
        return Err("episode arrays do not match its widths".into());
    }
    if e.sources.iter().any(|&s| s as usize >= m.source_names.len()) {
        return Err("source id without a name".into());
    }
    Ok(())
}

/// Each query's observations and goals agree in length.
fn validate_request(r: &CandidateRequest) -> Result<(), String> {
    let od = r.obs_dim as usize;
    for q in &r.queries {
        let rows = q.obs.len().checked_div(od).unwrap_or(0);
        if od == 0 || q.obs.len() % od != 0 || q.goals.len() != rows * q.per_obs as usize * 3 {
            return Err(format!("query for `{}`: array lengths do not agree", q.primitive));
        }
    }
    Ok(())
}

/// Why bytes were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Larger than the kind's limit.
    #[error("message of {0} bytes is over the limit")]
    Oversized(usize),
    /// Shorter than the envelope or the payload.
    #[error("message is truncated")]
    Truncated,
    /// Not a qmp envelope.
    #[error("not a qmp message")]
    Garbage,
    /// Another protocol version.
    #[error("protocol version {0}, this build speaks {PROTOCOL_VERSION}")]
    WrongVersion(u16),
    /// Another message kind than the topic carries.
    #[error("message kind {0} on the wrong topic")]
    WrongKind(u8),
    /// The payload does not decode, or fails validation.
    #[error("malformed message: {0}")]
    Malformed(String),
}

impl DecodeError {
    /// Short counter name for metrics.
    pub fn reason(&self) -> &'static str {
        match self {
            DecodeError::Oversized(_) => "oversized",
            DecodeError::Truncated => "truncated",
            DecodeError::Garbage => "garbage",
            DecodeError::WrongVersion(_) => "wrong_version",
            DecodeError::WrongKind(_) => "wrong_kind",
            DecodeError::Malformed(_) => "malformed",
        }
    }
}

const CONFIG: bincode::config::Configuration = bincode::config::standard();

/// Frames `msg` in the envelope.
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(1024);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.push(M::KIND);
    bincode::serde::encode_into_std_write(msg, &mut out, CONFIG).expect("writing to a Vec cannot fail");
    out
}

/// Unframes and decodes a message of kind `M`, checking size, envelope and contents.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    if bytes.len() > M::MAX_BYTES {
        return Err(DecodeError::Oversized(bytes.len()));
    }
    if bytes.len() < HEADER {
        return Err(if MAGIC.starts_with(bytes) {
            DecodeError::Truncated
        } else {
            DecodeError::Garbage
        });
    }
    if bytes[..2] != MAGIC {
        return Err(DecodeError::Garbage);
    }
    let version = u16::from_le_bytes([bytes[2], bytes[3]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::WrongVersion(version));
    }
    if bytes[4] != M::KIND {
        return Err(DecodeError::WrongKind(bytes[4]));
    }
    // The size check above bounds every allocation the decoder can make.
    let config = CONFIG.with_limit::<{ 64 << 20 }>();
    let (msg, used): (M, usize) = bincode::serde::decode_from_slice(&bytes[HEADER..], config).map_err(|e| match e {
        bincode::error::DecodeError::UnexpectedEnd { .. } => DecodeError::Truncated,
        other => DecodeError::Malformed(other.to_string()),
    })?;
    if used != bytes.len() - HEADER {
        return Err(DecodeError::Malformed(format!(
            "{} trailing bytes",
            bytes.len() - HEADER - used
        )));
    }
    msg.validate().map_err(DecodeError::Malformed)?;
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Episode, LearnerStatus};

    fn episode_msg() -> EpisodeMsg {
        let mut e = Episode::with_capacity(2, 3, 4, 1);
        e.obs = vec![0.0; 4];
        e.achieved = vec![0.0; 6];
        e.goal = vec![0.1; 3];
        e.actions = vec![0.5; 4];
        e.sources = vec![1];
        e.len = 1;
        EpisodeMsg {
            task: "reach".into(),
            incarnation: 1,
            actor: "a0".into(),
            seq: 3,
            policy_version: 7,
            source_names: vec!["actor".into(), "random".into()],
            episode: e,
        }
    }

    #[test]
    fn messages_round_trip() {
        let m = episode_msg();
        assert_eq!(decode::<EpisodeMsg>(&encode(&m)).unwrap(), m);
        let c = Control::Status(LearnerStatus {
            version: 3,
            backlog: 2,
            ..Default::default()
        });
        assert_eq!(decode::<Control>(&encode(&c)).unwrap(), c);
    }

    /// Each type has its own kind byte, and a candidate request whose
    /// arrays do not agree is refused as an episode is.
    #[test]
    fn kinds_differ_and_requests_are_checked() {
        let kinds = [
            EpisodeMsg::KIND,
            Weights::KIND,
            CandidateRequest::KIND,
            CandidateReply::KIND,
            ControlMsg::KIND,
            Control::KIND,
        ];
        assert_eq!(kinds, [1, 2, 3, 4, 5, 6]);
        let query = |goals: usize| crate::PrimitiveQuery {
            primitive: "reach".into(),
            obs: vec![0.0; 4],
            goals: vec![0.0; goals],
            per_obs: 2,
        };
        let request = |goals: usize| CandidateRequest {
            task: "push".into(),
            obs_dim: 2,
            queries: vec![query(goals)],
        };
        assert_eq!(decode::<CandidateRequest>(&encode(&request(12))).unwrap(), request(12));
        let err = decode::<CandidateRequest>(&encode(&request(11))).unwrap_err();
        assert_eq!(
            err,
            DecodeError::Malformed("query for `reach`: array lengths do not agree".into())
        );
    }

    #[test]
    fn bad_bytes_are_refused_by_reason() {
        let good = encode(&episode_msg());
        assert_eq!(decode::<EpisodeMsg>(b"hello world").unwrap_err().reason(), "garbage");
        assert_eq!(decode::<EpisodeMsg>(b"QM").unwrap_err().reason(), "truncated");
        for cut in [6, good.len() / 2, good.len() - 1] {
            let r = decode::<EpisodeMsg>(&good[..cut]).unwrap_err();
            assert!(
                matches!(r, DecodeError::Truncated | DecodeError::Malformed(_)),
                "{cut}: {r}"
            );
        }
        let mut v = good.clone();
        v[2] = 9;
        assert_eq!(decode::<EpisodeMsg>(&v).unwrap_err().reason(), "wrong_version");
        assert_eq!(decode::<Control>(&good).unwrap_err().reason(), "wrong_kind");
        let big = vec![0u8; EpisodeMsg::MAX_BYTES + 1];
        assert_eq!(decode::<EpisodeMsg>(&big).unwrap_err().reason(), "oversized");
        let mut extra = good.clone();
        extra.push(0);
        assert_eq!(decode::<EpisodeMsg>(&extra).unwrap_err().reason(), "malformed");
        // An inconsistent episode decodes but fails validation.
        let mut m = episode_msg();
        m.episode.actions.pop();
        assert_eq!(decode::<EpisodeMsg>(&encode(&m)).unwrap_err().reason(), "malformed");
        // Random bytes after a valid header never panic.
        let mut rng = 12345u64;
        for n in 0..500 {
            let mut b = good[..HEADER].to_vec();
            for _ in 0..(n % 97) {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                b.push((rng >> 33) as u8);
            }
            assert!(decode::<EpisodeMsg>(&b).is_err());
        }
    }
}
