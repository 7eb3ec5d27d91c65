//! The global-local multilinear model (paper §6.1, §6.2): training and the model file.

pub mod tucker;
