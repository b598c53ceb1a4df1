//! Identification: Levenberg-Marquardt ([`lm`]) on streamed normal equations ([`normal`]) with
//! robust losses ([`loss`]) from a closed-form start for an unknown sensor frame
//! ([`placement`]), the identifiability analysis ([`identifiability`], on the streamed QR factor
//! of [`qr`]), the covariance of the result ([`uncertainty`]) and the end-point error it
//! predicts ([`endpoint_prediction`]), residual statistics ([`validate`]), bars and stations off the fit ([`systematic`]), the time per stage of
//! a run ([`timing`]), and decompositions with bounded work ([`bounded`]).

pub mod bounded;
pub mod calibration;
pub mod diagnostics;
pub mod endpoint_prediction;
pub mod experiment;
pub mod gauge;
pub mod identifiability;
pub mod lm;
pub mod loss;
pub mod normal;
pub mod null_projection;
pub mod placement;
pub mod qr;
mod qr_simd;
pub mod rank;
mod rank_k;
pub mod sockets;
pub mod start;
pub mod systematic;
pub mod timing;
pub mod uncertainty;
pub mod validate;
