//! The model: what a finished training run learned, as the evaluation, the command line and the
//! nodes read it. It is training's last checkpoint, marked complete: the file format lives with
//! training (`train::checkpoint`), which writes it.

pub use crate::method::train::checkpoint::{FORMAT, Model, ModelError, VERSION};
