//! Output for people and programs: tables, CSV and JSON files, SVG charts
//! and layout drawings.

pub mod analysis;
pub mod calibration;
#[cfg(feature = "marl")]
pub mod curve;
pub mod draw;
pub mod headroom;
#[cfg(feature = "marl")]
pub mod mappo;
pub mod plots;
pub mod replay;
pub mod report;
#[cfg(feature = "marl")]
pub mod search;
pub mod svg;
pub mod sweep;
pub mod table;
pub mod timeline;
