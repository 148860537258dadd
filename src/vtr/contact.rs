//! Collision regions that are one contact: the pieces of the collision set that lie together
//! and are met over the same stretch of the run.
//!
//! The collision set's connected components split wherever the cloud has a hole. A thin IV pole
//! seen by three cameras has holes of a few centimetres along it, and the C's arc passing along
//! the pole gave 6–9 regions: a stack of plates in the 3D view, and as many things to clear in
//! the list, for one pole. So pieces are joined into one region when
//! - they are the same kind of obstruction ([`Obstruction`]),
//! - their hit intervals overlap or touch (within [`STEP_GAP`] steps), and
//! - some voxel of one lies within [`BRIDGE_M`] of a voxel of the other.
//!
//! The pole's top and its foot, met by the arc on its way out and on its way back, stay two
//! regions: they are two moments of the run. Joining is transitive: a chain of pieces each near
//! the next is one region.

use glam::{IVec3, Vec3};
use rustc_hash::FxHashMap;

use super::result::{Obstruction, Region};

/// How far apart two pieces may lie and still be one contact, metres (voxel centre to voxel
/// centre). An IV bag hangs 9 cm beside its pole; a hole in a thin object's cloud spans a few
/// centimetres.
pub const BRIDGE_M: f32 = 0.10;

/// How many sweep steps apart two pieces' hit intervals may be and still be one contact.
pub const STEP_GAP: usize = 1;

/// One piece of the collision set: a connected component that was confirmed.
pub(super) struct Piece<'a> {
    /// Its voxel centres, room frame, metres.
    pub centres: &'a [Vec3],
    /// The first and last sweep steps at which it is within reach.
    pub steps: (usize, usize),
    /// What it is, as far as its place tells.
    pub what: Obstruction,
}

/// Groups the pieces into contacts: each group lists piece indices, ascending; the groups are in
/// the order of their first piece.
pub(super) fn contacts(pieces: &[Piece<'_>], bridge_m: f32, step_gap: usize) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..pieces.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let boxes: Vec<(Vec3, Vec3)> = pieces.iter().map(|p| bounds(p.centres)).collect();
    let mut buckets: Vec<Option<Buckets>> = (0..pieces.len()).map(|_| None).collect();
    for i in 0..pieces.len() {
        for j in i + 1..pieces.len() {
            let (a, b) = (&pieces[i], &pieces[j]);
            let together_in_time =
                b.steps.0 <= a.steps.1 + step_gap && a.steps.0 <= b.steps.1 + step_gap;
            if a.what != b.what || !together_in_time {
                continue;
            }
            // The boxes' gap bounds every pair of voxels' distance from below.
            let gap = (boxes[i].0 - boxes[j].1)
                .max(boxes[j].0 - boxes[i].1)
                .max(Vec3::ZERO);
            if gap.length() > bridge_m || root(&mut parent, i) == root(&mut parent, j) {
                continue;
            }
            // The larger piece goes into buckets; the smaller one's voxels look around them.
            let (big, small) = if a.centres.len() >= b.centres.len() {
                (i, j)
            } else {
                (j, i)
            };
            let near = buckets[big]
                .get_or_insert_with(|| Buckets::new(pieces[big].centres, bridge_m))
                .any_within(pieces[small].centres, bridge_m);
            if near {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut group_of_root: FxHashMap<usize, usize> = FxHashMap::default();
    for i in 0..pieces.len() {
        let r = root(&mut parent, i);
        let g = *group_of_root.entry(r).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    groups
}

/// One region from the confirmed regions of a contact (`parts`, non-empty): their voxels,
/// extents, times, angles and links together, the smallest exact distance, and their pieces'
/// boxes. The id and the suggestion are the caller's (the suggestion depends on the place).
pub(super) fn join(parts: &[&Region]) -> Region {
    let first = parts[0];
    let voxels: usize = parts.iter().map(|r| r.voxels).sum();
    let weighted = parts.iter().fold(Vec3::ZERO, |a, r| {
        a + Vec3::from(r.centroid_m) * r.voxels as f32
    });
    let fold3 = |f: fn(Vec3, Vec3) -> Vec3, pick: fn(&Region) -> [f32; 3]| {
        parts
            .iter()
            .map(|r| Vec3::from(pick(r)))
            .reduce(f)
            .unwrap_or(Vec3::ZERO)
            .into()
    };
    let angle_range_deg = parts
        .iter()
        .map(|r| r.angle_range_deg)
        .reduce(|a, b| a.zip(b).map(|(a, b)| [a[0].min(b[0]), a[1].max(b[1])]))
        .flatten();
    let mut links: Vec<String> = parts.iter().flat_map(|r| r.links.clone()).collect();
    links.sort();
    links.dedup();
    Region {
        id: first.id,
        centroid_m: (weighted / voxels.max(1) as f32).into(),
        min_m: fold3(Vec3::min, |r| r.min_m),
        max_m: fold3(Vec3::max, |r| r.max_m),
        voxels,
        time_range_s: [
            parts
                .iter()
                .map(|r| r.time_range_s[0])
                .fold(f64::MAX, f64::min),
            parts
                .iter()
                .map(|r| r.time_range_s[1])
                .fold(f64::MIN, f64::max),
        ],
        angle_range_deg,
        links,
        confirmed: parts.iter().all(|r| r.confirmed),
        exact_distance_m: parts
            .iter()
            .map(|r| r.exact_distance_m)
            .fold(f32::MAX, f32::min),
        suggestion: first.suggestion.clone(),
        what: first.what,
        piece_boxes_m: parts.iter().flat_map(|r| r.piece_boxes()).collect(),
    }
}

/// The bounding box of some points.
fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points.iter().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// Points hashed into cubes of the search radius: the points within the radius of a query lie
/// in the 27 cubes around it.
struct Buckets {
    size_m: f32,
    cubes: FxHashMap<IVec3, Vec<Vec3>>,
}

impl Buckets {
    fn new(points: &[Vec3], size_m: f32) -> Self {
        let mut cubes: FxHashMap<IVec3, Vec<Vec3>> = FxHashMap::default();
        for p in points {
            cubes
                .entry((*p / size_m).floor().as_ivec3())
                .or_default()
                .push(*p);
        }
        Self { size_m, cubes }
    }

    /// True when one of `queries` lies within `radius_m` (at most the cube size) of a point.
    fn any_within(&self, queries: &[Vec3], radius_m: f32) -> bool {
        let r2 = radius_m * radius_m;
        queries.iter().any(|q| {
            let c = (*q / self.size_m).floor().as_ivec3();
            (-1..=1).any(|dz| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dx| {
                        self.cubes
                            .get(&(c + IVec3::new(dx, dy, dz)))
                            .is_some_and(|ps| ps.iter().any(|p| p.distance_squared(*q) <= r2))
                    })
                })
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical run of 1 cm voxels at (x, y) from z0 to z1.
    fn column(x: f32, y: f32, z0: f32, z1: f32) -> Vec<Vec3> {
        let n = ((z1 - z0) / 0.01).round() as usize;
        (0..=n)
            .map(|k| Vec3::new(x, y, z0 + 0.01 * k as f32))
            .collect()
    }

    fn piece(centres: &[Vec3], steps: (usize, usize)) -> Piece<'_> {
        Piece {
            centres,
            steps,
            what: Obstruction::Object,
        }
    }

    #[test]
    fn a_pole_with_holes_met_in_one_pass_is_one_contact_and_its_second_pass_another() {
        // The pole's foot in three pieces with 3 cm holes, met during steps 40-60; its top,
        // 70 cm higher, met during steps 10-20; a bag 9 cm beside the top, met then too.
        let foot = [
            column(-0.7, 0.0, -0.66, -0.56),
            column(-0.7, 0.0, -0.53, -0.32),
            column(-0.7, 0.0, -0.29, -0.16),
        ];
        let top = column(-0.7, 0.0, 0.53, 0.81);
        let bag = column(-0.61, 0.0, 0.64, 0.80);
        let pieces = vec![
            piece(&foot[1], (42, 55)),
            piece(&top, (10, 18)),
            piece(&foot[0], (40, 50)),
            piece(&bag, (12, 20)),
            piece(&foot[2], (50, 60)),
        ];
        assert_eq!(
            contacts(&pieces, BRIDGE_M, STEP_GAP),
            vec![vec![0, 2, 4], vec![1, 3]]
        );
    }

    #[test]
    fn pieces_apart_in_space_or_time_or_kind_stay_apart() {
        let a = column(0.0, 0.0, 0.0, 0.2);
        let far = column(0.15, 0.0, 0.0, 0.2);
        let near = column(0.05, 0.0, 0.0, 0.2);
        // 15 cm apart at the same time: two contacts.
        assert_eq!(
            contacts(
                &[piece(&a, (0, 5)), piece(&far, (0, 5))],
                BRIDGE_M,
                STEP_GAP
            )
            .len(),
            2
        );
        // 5 cm apart but two steps between their intervals: two contacts; one step: one.
        assert_eq!(
            contacts(
                &[piece(&a, (0, 5)), piece(&near, (8, 9))],
                BRIDGE_M,
                STEP_GAP
            )
            .len(),
            2
        );
        assert_eq!(
            contacts(
                &[piece(&a, (0, 5)), piece(&near, (6, 9))],
                BRIDGE_M,
                STEP_GAP
            )
            .len(),
            1
        );
        // Near and together, but the patient and an object: two.
        let mut p = piece(&near, (0, 5));
        p.what = Obstruction::PatientOrTable;
        assert_eq!(
            contacts(&[piece(&a, (0, 5)), p], BRIDGE_M, STEP_GAP).len(),
            2
        );
    }

    #[test]
    fn a_joined_region_spans_its_parts() {
        let r = |id, c: [f32; 3], v, t: [f64; 2], a: [f64; 2], link: &str, d| Region {
            id,
            centroid_m: c,
            min_m: (Vec3::from(c) - 0.05).into(),
            max_m: (Vec3::from(c) + 0.05).into(),
            voxels: v,
            time_range_s: t,
            angle_range_deg: Some(a),
            links: vec![link.into()],
            confirmed: true,
            exact_distance_m: d,
            suggestion: String::new(),
            what: Obstruction::Object,
            piece_boxes_m: Vec::new(),
        };
        let a = r(
            0,
            [0.0, 0.0, 0.0],
            30,
            [1.0, 2.0],
            [-60.0, -40.0],
            "c_arc",
            0.01,
        );
        let b = r(
            3,
            [0.0, 0.0, 0.4],
            10,
            [1.5, 2.5],
            [-50.0, -30.0],
            "detector",
            0.004,
        );
        let j = join(&[&a, &b]);
        assert_eq!(j.voxels, 40);
        assert!((j.centroid_m[2] - 0.1).abs() < 1e-6);
        assert_eq!(j.min_m, a.min_m);
        assert_eq!(j.max_m, [a.max_m[0], a.max_m[1], b.max_m[2]]);
        assert_eq!(j.time_range_s, [1.0, 2.5]);
        assert_eq!(j.angle_range_deg, Some([-60.0, -30.0]));
        assert_eq!(j.links, vec!["c_arc".to_string(), "detector".to_string()]);
        assert_eq!(j.exact_distance_m, 0.004);
        assert_eq!(j.pieces(), 2);
        assert_eq!(
            j.piece_boxes(),
            vec![(a.min_m, a.max_m), (b.min_m, b.max_m)]
        );
    }
}
