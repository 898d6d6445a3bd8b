//! Actors on other hosts: the Zenoh bridge between a host's iceoryx2 services and the
//! learner host's, the deployment's certificate authority and hosts' identities, and `bench
//! flood`, a hostile peer for measuring what a flood costs. The only crate with zenoh and
//! rcgen; it knows nothing of runs (the `run` crate starts a bridge as one more process).

pub mod bridge;
pub mod certs;
pub mod flood;
