//! swarmrig: the server of an overhead-camera swarm-robotics lab.
//!
//! The module tree follows the data flow of a session:
//!
//! ```text
//! frames ─▶ vision::detect ─▶ vision::localize ─▶ vision::track ─▶ control ─▶ drive ─▶ link
//!  (OpenCV)   (AprilTag)       (floor poses)        (tracks)      (velocity)  (wheels)  (radio)
//! ```
//!
//! Every stage is a pure, synchronous core with a `step` method; I/O happens
//! only at the edges ([`frames`] reads pixels, [`link`] writes to robots) and
//! [`runtime`] is the async glue that moves values between the stages.
//! Each stage owns its settings section and validates its own fields with
//! [`checks::Problems`]; [`config`] turns one TOML file plus command-line
//! overrides into a validated [`config::Settings`] composed of them. Stages
//! never import `config`, `runtime`, `cli`, `view`, `operator`, `nodes`, `bridge` or `rig`
//! (docs/architecture.md; checked by `tests/it/architecture.rs`).
//! [`fixture`] renders synthetic footage for tests, and [`rig`] closes the
//! loop without hardware: simulated robots filmed by a rendering camera.
//! [`bridge`] lets a controller outside the server (the Python API) drive
//! the robots through the same safety checks.

pub mod bridge;
pub mod camera;
pub mod checks;
pub mod cli;
pub mod config;
pub mod control;
pub mod drive;
pub mod errors;
pub mod fixture;
pub mod frames;
pub mod geometry;
pub mod keys;
pub mod link;
pub mod nodes;
pub mod operator;
pub mod record;
pub mod refusals;
pub mod rig;
pub mod runtime;
pub mod sim;
pub mod tags;
pub mod view;
pub mod vision;
