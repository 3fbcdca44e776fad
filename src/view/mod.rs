//! The live view: a page served over HTTP (axum) during `run` and `replay`
//! that shows the arena to scale with every robot, its team, heading, trail
//! and link, the team goals and the segregation metrics as they evolve, and
//! lets the operator pause, e-stop and move a team's goal.
//!
//! The pipeline publishes a [`state::Snapshot`] after every frame and tick
//! into a `watch` channel; the view, on a thread and runtime of its own,
//! serialises it once per period at the configured rate and sends that to
//! every page. Controls from the page go to the same
//! [`crate::operator::Controls`] the terminal uses. The page's assets are
//! compiled into the binary; [`guard`] decides who may connect (Host,
//! Origin, token, a connection limit).

pub mod guard;
pub mod server;
pub mod state;

pub use server::{serve, ServeOptions, ViewServer};
pub use state::{Scene, Snapshot};
