//! The session: poses and settings saved as `rodcal.session/1` and restored
//! from it, as JSON text ([`Engine::session_json`]) or as bytes
//! ([`Engine::session_bytes`]: postcard, the same fields in order but the
//! configuration).
//!
//! The page keeps the bytes: in the wasm module postcard's decoder weighs
//! about half of what reading the same types from JSON did (`Engine.restore`
//! 9.3 kB of the module's gzip, through serde-wasm-bindgen 20.6 kB; through
//! serde_json it would weigh 26 kB more). [`Session::into_bytes`] and
//! [`Session::from_bytes`] are `#[inline]`, so that the module's copy is
//! compiled where rodcal-wasm calls them, for size.

#[allow(unused_imports)]
use super::*;

/// The whole state of a session that survives a reload: what
/// [`Engine::session`] gives and [`Engine::from_session`] takes back.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Session {
    schema: String,
    config: EngineConfig,
    poses: Vec<Pose>,
    next_id: u32,
    mag_thin: Vec<Thinned>,
    acc_thin: Vec<Thinned>,
    gyro: GyroPairs,
    /// Absent in sessions saved before it existed.
    #[serde(default)]
    mag_turn: Vec<TurnSums>,
    gyro_segments: u64,
    /// Absent in sessions saved before it existed.
    #[serde(default)]
    between: Vec<crate::between::Stretch>,
    health: Vec<[Health; 3]>,
    stats: ParseStats,
    format: Option<Format>,
    cycles: u64,
    /// The line rate of a stream without times, once known (timing.rs).
    /// Absent in sessions saved before it existed.
    #[serde(default)]
    line_rate: Option<LineRate>,
}

pub(super) const SESSION_SCHEMA: &str = "rodcal.session/1";

/// A session as its bytes hold it: [`Session`] but for the configuration,
/// which the page's engine never changes ([`EngineConfig::new`]) and which
/// the restore takes from its caller (a saved session then runs with this
/// version's thresholds). Leaving it out keeps its decoder, every threshold
/// of the analysis, out of the wasm: 1.8 kB of gzip.
#[derive(Serialize, Deserialize)]
struct SessionBytes {
    schema: String,
    poses: Vec<Pose>,
    next_id: u32,
    mag_thin: Vec<Thinned>,
    acc_thin: Vec<Thinned>,
    gyro: GyroPairs,
    mag_turn: Vec<TurnSums>,
    gyro_segments: u64,
    between: Vec<crate::between::Stretch>,
    health: Vec<[Health; 3]>,
    stats: ParseStats,
    format: Option<Format>,
    cycles: u64,
}

impl Session {
    /// The session as bytes: postcard, the fields in order, all but the
    /// configuration.
    #[inline]
    pub fn into_bytes(self) -> Vec<u8> {
        let Session { schema, config: _, poses, next_id, mag_thin, acc_thin, gyro, mag_turn, gyro_segments, between, health, stats, format, cycles, line_rate } = self;
        let b = SessionBytes { schema, poses, next_id, mag_thin, acc_thin, gyro, mag_turn, gyro_segments, between, health, stats, format, cycles };
        // Fails only on a sequence of unknown length, which the types have not.
        let mut bytes = postcard::to_allocvec(&b).unwrap_or_default();
        // A stream's line rate follows the session, when there is one: the
        // bytes of every other session are what they were before it existed.
        if let Some(r) = line_rate {
            bytes.extend(postcard::to_allocvec(&r).unwrap_or_default());
        }
        bytes
    }

    /// A session from its bytes ([`Session::into_bytes`]) and the
    /// configuration to run it with: postcard's decoder, then nothing may be
    /// left over.
    #[inline]
    pub fn from_bytes(bytes: &[u8], config: EngineConfig) -> Result<Session> {
        let bad = |what: &str| Error::new(ErrorKind::BadSession, what.to_string());
        let (b, line_rate) = match postcard::take_from_bytes::<SessionBytes>(bytes) {
            Ok((b, [])) => (b, None),
            Ok((b, rest)) => match postcard::take_from_bytes::<LineRate>(rest) {
                Ok((r, [])) => (b, Some(r)),
                _ => return Err(bad("bytes left over after the session")),
            },
            Err(e) => return Err(bad(&e.to_string())),
        };
        let SessionBytes { schema, poses, next_id, mag_thin, acc_thin, gyro, mag_turn, gyro_segments, between, health, stats, format, cycles } = b;
        Ok(Session { schema, config, poses, next_id, mag_thin, acc_thin, gyro, mag_turn, gyro_segments, between, health, stats, format, cycles, line_rate })
    }
}

impl Engine {
    /// The session as JSON text (poses, thinned motion data, counters).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn session_json(&self) -> String {
        serde_json::to_string(&self.session()).unwrap_or_default()
    }

    /// A new engine from [`Engine::session_json`] text.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn restore(json: &str) -> Result<Engine> {
        let s: Session = serde_json::from_str(json).map_err(|e| Error::new(ErrorKind::BadSession, e.to_string()))?;
        Engine::from_session(s)
    }

    /// The session as bytes: [`Session`] but its configuration, encoded
    /// with postcard, what the page saves (the wasm module's `session()`
    /// gives the same bytes).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn session_bytes(&self) -> Vec<u8> {
        self.session().into_bytes()
    }

    /// A new engine from [`Engine::session_bytes`] bytes, run with `config`
    /// (the page's is [`EngineConfig::new`]); fails on damaged bytes (or on
    /// bytes left over after the session).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn restore_bytes(bytes: &[u8], config: EngineConfig) -> Result<Engine> {
        Engine::from_session(Session::from_bytes(bytes, config)?)
    }

    /// The session state (poses, thinned motion data, counters).
    pub fn session(&self) -> Session {
        Session {
            schema: SESSION_SCHEMA.into(),
            config: self.cfg,
            poses: self.poses.clone(),
            next_id: self.next_id,
            mag_thin: self.mag_thin.clone(),
            acc_thin: self.acc_thin.clone(),
            gyro: self.gyro.clone(),
            mag_turn: self.mag_turn.clone(),
            gyro_segments: self.gyro_segments,
            between: self.between.done.clone(),
            health: self.health.clone(),
            stats: self.parse_stats(),
            format: self.parser.format().or(self.base_format),
            cycles: self.n_cycles,
            line_rate: self.line_rate,
        }
    }

    /// A new engine from a [`Session`]; fails on a damaged one.
    pub fn from_session(s: Session) -> Result<Engine> {
        if s.schema != SESSION_SCHEMA {
            return Err(Error::new(ErrorKind::BadSession, format!("unknown session schema {:?}", s.schema)));
        }
        if s.mag_thin.len() != MAX_SENSORS || s.acc_thin.len() != MAX_SENSORS || s.health.len() != MAX_SENSORS {
            return Err(Error::new(ErrorKind::BadSession, "session holds the wrong number of sensors"));
        }
        if s.poses.len() > MAX_POSES {
            return Err(Error::new(ErrorKind::BadSession, format!("session holds more than {MAX_POSES} poses")));
        }
        if s.poses.iter().any(|p| p.sensors.iter().any(|sp| sp.sensor as usize >= MAX_SENSORS)) {
            return Err(Error::new(ErrorKind::BadSession, "session holds a sensor id out of range"));
        }
        let mut e = Engine::new(s.config);
        e.poses = s.poses;
        e.next_id = s.next_id.max(e.poses.iter().map(|p| p.id + 1).max().unwrap_or(1));
        e.mag_thin = s.mag_thin;
        e.acc_thin = s.acc_thin;
        e.gyro = s.gyro;
        if s.mag_turn.len() == MAX_SENSORS && s.mag_turn.iter().all(|t| t.s.len() == crate::motion::TURN_PACKED) {
            e.mag_turn = s.mag_turn;
        }
        e.gyro_segments = s.gyro_segments;
        // The stretch in progress is not saved: the next starts at the next pose.
        e.between.done = s.between;
        e.between.done.truncate(MAX_POSES);
        e.health = s.health;
        e.base_stats = s.stats;
        e.base_format = s.format;
        e.n_cycles = s.cycles;
        if let Some(r) = s.line_rate.filter(|r| r.hz.is_finite() && r.hz > 0.0) {
            // The stream goes on at the rate it was found to have.
            e.parser.set_synth_period_ms(1000.0 / r.hz);
            e.line_rate = Some(r);
        }
        e.table = table_index(&e.poses);
        if let Some(p) = e.poses.last() {
            e.detector.learn_rest(p);
        }
        Ok(e)
    }
}
