//! What an override covers. An operator who starts a scan over the virtual test run's warning
//! accepts the collision regions the test run showed them, and nothing else: the interlock lets
//! the run through only when everything its own check meets lies in those regions
//! ([`all_accepted`]), and the move watch stops the run only for what meets none of them. A
//! check that could not be made (no room cloud, a cloud it could not read) is never covered.

/// A room-frame box, metres: its lowest and its highest corner.
pub type Box3 = ([f32; 3], [f32; 3]);

/// How far apart a region a check meets and one the operator accepted may lie and still be the
/// same thing, metres: a later check's cloud is a later frameset's, seen with the C-arm
/// elsewhere, so more of an object can show than the test run saw.
pub const ACCEPTED_GAP_M: f32 = 0.03;

/// True when every one of the `met` boxes (a check's confirmed regions, piece by piece) meets,
/// within [`ACCEPTED_GAP_M`], one of the `accepted` boxes: the regions of the test run the
/// operator overrode. False when nothing was accepted, or nothing met (a check that says
/// nothing of where its collision is cannot be matched with what the operator saw).
pub fn all_accepted(met: impl IntoIterator<Item = Box3>, accepted: &[Box3]) -> bool {
    let meets = |(lo, hi): &Box3, (alo, ahi): &Box3| {
        (0..3).all(|k| lo[k] <= ahi[k] + ACCEPTED_GAP_M && hi[k] >= alo[k] - ACCEPTED_GAP_M)
    };
    let mut any = false;
    !accepted.is_empty()
        && met.into_iter().all(|m| {
            any = true;
            accepted.iter().any(|a| meets(&m, a))
        })
        && any
}
