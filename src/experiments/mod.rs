//! The paper's experiments as reports: many runs over seeds, then figures, tables and a
//! computed verdict.

pub mod hierarchy;
pub mod hypothesis4;
pub mod sweep;
