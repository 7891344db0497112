//! Studies of the model and the engine: the calibration gates ([`gates`]), the criteria that
//! judge the paper's results ([`criteria`]), the reproduction of the paper ([`reproduce`])
//! and the benchmarks ([`bench`]).

pub mod bench;
pub mod criteria;
pub mod gates;
pub mod reproduce;
