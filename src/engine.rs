//! (in progress)
/// Placeholder until the engine lands.
pub struct Engine;
/// Placeholder until the engine lands.
pub struct EngineConfig;
