//! The paper's experiments as reports: many runs over seeds, then figures, tables and a
//! computed verdict.

pub mod hypothesis4;
pub mod sweep;
pub mod switch;
