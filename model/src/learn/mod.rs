//! Learning the networks and measuring them (paper eq. 12-13 and Table 1): [`train`],
//! [`eval`], and where the project's public data lives ([`data`]).

pub mod data;
pub mod eval;
pub mod train;
