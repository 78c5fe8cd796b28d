//! Output for people and programs: tables, CSV and JSON files, SVG charts
//! and layout drawings.

pub mod draw;
pub mod plots;
pub mod report;
pub mod svg;
