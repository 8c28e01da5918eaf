//! The observation planes, one table that the writer, the channel variants
//! (`Channels::shows`), the text view and the recordings read. It imports nothing, so the
//! config and the observation writer both read it without importing each other.

/// One plane of an observation.
pub struct Plane {
    /// Its letter in a variant's name (`LAT` shows the L, A and T planes).
    pub letter: &'static str,
    pub name: &'static str,
}

/// The observation planes, in their order.
pub const PLANE_TABLE: [Plane; PLANES] = [
    Plane {
        letter: "L",
        name: "walls",
    },
    Plane {
        letter: "A",
        name: "learner",
    },
    Plane {
        letter: "T",
        name: "teacher",
    },
    Plane {
        letter: "G",
        name: "goal",
    },
];
pub const PLANES: usize = 4;
pub const WALLS: usize = 0;
pub const LEARNER: usize = 1;
pub const TEACHER: usize = 2;
pub const GOAL: usize = 3;
