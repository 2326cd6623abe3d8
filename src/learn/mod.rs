//! Learning Θ = [c_k, c_d, k_p, k_d] of the coupled cooperative primitive (Sec. II-C): the
//! update rules ([`pi2`]: the paper's PI² and PI^BB). The learning schedule inside `run` and the
//! offline `learn-ccp` build on them.

pub mod pi2;
pub mod schedule;
