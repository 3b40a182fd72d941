//! dlg-analyze: flat DIAL, RIAL and hierarchical DIAL on the Dungeon Lever Game family of
//! Ossenkopf, Jorgensen and Geihs (SAC'19), with an exact record of the gradient that reaches
//! every message, and the paper's experiments as reports.
//!
//! # Architecture
//!
//! An analysis TOML (`analyses/*.toml`, compiled in by [`analyses`]) is parsed and validated
//! into a [`Config`] by [`config`]. [`game`] turns it into a batched game behind the
//! [`game::Game`] trait, which gives observations, legal-action masks and who receives whose
//! message. [`model`] holds the shared recurrent Q-network ([`model::QNet`]: embeddings,
//! LSTM or GRU, head, and the DRU of [`model::dru`]) that maps them to Q-values and message
//! logits. [`learn::rollout`](mod@learn::rollout) plays one batched episode into an [`episode::Episode`], deciding
//! message availability once and attaching a probe variable to every delivered message;
//! [`learn::dial`] (or [`learn::rial`], [`learn::hierarchy`]) computes the TD loss, runs one
//! backward pass and the optimiser step of [`learn::optim`]. [`probe`] reads the gradients at
//! the probes into per-epoch statistics ([`probe::EpisodeGrads`]) and per-trial records
//! ([`probe::TrialRecord`]). [`run`] trains one configuration and writes its run directory;
//! [`experiments`] runs many seeds in parallel and builds a report directory (CSV tables,
//! PNG figures, `index.md` with a computed verdict, `summary.json`) through [`report`].
//! [`cli`] maps the command line onto these, and every fallible step returns the one
//! [`Error`] of [`error`]. `docs/reference-code.md` describes the paper's original code, whose
//! section numbers the module docs cite.
//!
//! The modules form layers, each using only lower ones (`tests/layers.rs` checks the top-level
//! modules and the submodules of `learn`, `model` and `probe` for import cycles): [`error`],
//! [`rng`] and [`progress`] at the bottom; [`game`], [`model`], [`report`]; [`config`] and
//! [`episode`] (the record a rollout writes); [`probe`], which reads only that record and
//! the gradients; [`learn`]; [`run`] and [`bench`](mod@bench); [`experiments`]; [`cli`].

pub mod alloc;
pub mod analyses;
pub mod bench;
pub mod build_info;
pub mod check;
pub mod cli;
pub mod config;
pub mod episode;
pub mod error;
pub mod experiments;
pub mod game;
pub mod interrupt;
pub mod learn;
pub mod model;
pub mod probe;
pub mod progress;
pub mod report;
pub mod rng;
pub mod run;

pub use config::Config;
pub use error::{Error, Result};
