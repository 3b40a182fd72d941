pub mod game;
pub mod rng;
