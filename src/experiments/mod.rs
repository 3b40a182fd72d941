//! The paper's experiments as reports: many runs over seeds, then figures, tables and a
//! computed verdict.

pub mod figures;
pub mod gradflow;
pub mod hierarchy;
pub mod hypothesis1;
pub mod hypothesis4;
pub mod imitation;
pub mod runs;
pub mod scaffold;
pub mod sensitivity;
pub mod sweep;
pub mod switch;
