//! What a plant is: the user's RON description ([`layout`]), checked, and
//! its compiled, read-only form ([`plant`]) that everything else runs on.

pub mod ids;
pub mod layout;
pub mod params;
pub mod plant;
pub mod ronfile;
