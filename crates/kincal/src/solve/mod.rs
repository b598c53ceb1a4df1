//! Identification: Levenberg-Marquardt ([`lm`]) on streamed normal equations ([`normal`]) with
//! robust losses ([`loss`]), the identifiability analysis ([`identifiability`], on the streamed
//! QR factor of [`qr`]), the covariance of the result ([`uncertainty`]) and residual statistics
//! ([`validate`]), and the time per stage of a run ([`timing`]).

pub mod calibration;
pub mod diagnostics;
pub mod experiment;
pub mod identifiability;
pub mod lm;
pub mod loss;
pub mod normal;
pub mod qr;
pub mod rank;
pub mod timing;
pub mod uncertainty;
pub mod validate;
