//! The simulator's error type.

/// Everything that can go wrong when building or rendering a simulated world.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A part name that is not in the catalogue.
    #[error("unknown part `{0}` (known: {1})")]
    UnknownPart(String, String),
    /// A scene preset or kind name that does not exist.
    #[error(
        "unknown scene preset `{0}` (use scene1, scene2, scene3, random1, random2 or random3)"
    )]
    UnknownPreset(String),
    /// A light level name that does not exist.
    #[error("unknown light level `{0}` (use optimal, worse or poor)")]
    UnknownLight(String),
    /// A colour name that does not exist.
    #[error("unknown colour `{0}` (use yellow, red, blue, green, orange, white or wood)")]
    UnknownColour(String),
    /// A background name that does not exist.
    #[error("unknown background `{0}` (use plain, wood, cloth or clutter)")]
    UnknownBackground(String),
    /// A numeric parameter outside its allowed range (or not finite).
    #[error("{name} = {value} is out of range ({allowed})")]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// Human-readable allowed range.
        allowed: &'static str,
    },
    /// The requested geometry cannot be rendered (e.g. the camera sees no table).
    #[error("invalid geometry: {0}")]
    Geometry(String),
}

/// Result type of the simulator.
pub type Result<T> = std::result::Result<T, SimError>;

/// Checks that `value` is finite and in `[lo, hi]`.
pub(crate) fn check_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    allowed: &'static str,
) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SimError::OutOfRange {
            name,
            value,
            allowed,
        })
    }
}
