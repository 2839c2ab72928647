//! The room's static objects: furniture, marker-coloured distractors and a pole, as shapes
//! the ray caster draws into both cameras' backgrounds (so they are consistent in both
//! views, occlude the figure where they stand in front of it, and count as occluders in the
//! ground truth's visible fractions).
//!
//! World metres; the person stands at the origin facing +Z, the wall is `z = -1`, the floor
//! `y = 0`. The floor shows in the images only behind the person (`z < -0.75` at the default
//! rig), so the rug lies there.

use glam::DVec3;

use super::raster::{Finish, Prim, Rgb, Shape};

/// Which groups of objects to place.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RoomObjects {
    /// A sofa, a table, a cabinet, a wall shelf and a stand (muted colours).
    pub furniture: bool,
    /// Marker-coloured things: a crimson rug, a pink poster, a blue cushion on the sofa, a
    /// blue ball of a marker's exact colour and size on the stand at hand height, a pink mug
    /// on the table, a yellow-green ball on the shelf. Distractors sit on the furniture, so
    /// they bring it along.
    pub distractors: bool,
    /// A thin vertical pole (a coat stand) between the person and the cameras, shorter than
    /// the shoulders, that can hide a lowered elbow from one camera.
    pub pole: bool,
}

const AXES: [DVec3; 3] = [DVec3::X, DVec3::Y, DVec3::Z];

/// The blue ball on the stand: centre, world metres (its radius is the marker radius).
pub const BALL: DVec3 = DVec3::new(-0.85, 1.19, -0.3);
/// The yellow-green ball on the wall shelf: centre and radius.
pub const GREEN_BALL: (DVec3, f64) = (DVec3::new(0.75, 1.197, -0.92), 0.045);
/// The pole: foot on the floor (x, z), top height, radius.
pub const POLE: (f64, f64, f64, f64) = (0.24, 1.0, 1.28, 0.03);

fn cuboid(c: DVec3, half: DVec3, color: Rgb) -> Prim {
    Prim {
        shape: Shape::Cuboid {
            c,
            axes: AXES,
            half,
        },
        color,
        finish: Finish::Matte,
    }
}

fn v(x: f64, y: f64, z: f64) -> DVec3 {
    DVec3::new(x, y, z)
}

const SOFA: Rgb = [112.0, 98.0, 90.0];
const WOOD: Rgb = [150.0, 118.0, 88.0];
const DARK_WOOD: Rgb = [92.0, 70.0, 56.0];
const SHELF: Rgb = [182.0, 176.0, 166.0];
const METAL: Rgb = [78.0, 78.0, 84.0];
/// Pink of about the shoulders' hue (338 degrees) but paler: saturation 0.59, not 0.77.
pub const POSTER_PINK: [u8; 3] = [226, 92, 140];
/// A pink mug, hue about 333 degrees.
pub const MUG_PINK: [u8; 3] = [232, 120, 170];
/// Yellow-green, hue about 100 degrees (the elbows' green is 133).
pub const YELLOW_GREEN: [u8; 3] = [95, 195, 45];

fn f(c: [u8; 3]) -> Rgb {
    c.map(f32::from)
}

/// The objects `which` asks for, in world coordinates; `hand` and `shoulder` are the base
/// marker colours and `marker_radius` the markers' radius (the blue ball's size).
pub fn room_prims(
    which: RoomObjects,
    shoulder: [u8; 3],
    hand: [u8; 3],
    marker_radius: f64,
) -> Vec<Prim> {
    let mut out = Vec::new();
    if which.furniture || which.distractors {
        // Sofa against the wall on the person's left (the image's right): seat, back, arm.
        out.push(cuboid(v(1.3, 0.21, -0.6), v(0.65, 0.21, 0.35), SOFA));
        out.push(cuboid(v(1.3, 0.61, -0.87), v(0.65, 0.19, 0.08), SOFA));
        out.push(cuboid(v(0.7, 0.52, -0.6), v(0.05, 0.10, 0.35), SOFA));
        // Table on the right, with four legs.
        out.push(cuboid(v(-1.2, 0.71, -0.45), v(0.3, 0.02, 0.25), WOOD));
        for (dx, dz) in [(-0.26, -0.21), (0.26, -0.21), (-0.26, 0.21), (0.26, 0.21)] {
            out.push(cuboid(
                v(-1.2 + dx, 0.345, -0.45 + dz),
                v(0.02, 0.345, 0.02),
                WOOD,
            ));
        }
        // A tall cabinet at the far right.
        out.push(cuboid(v(-1.85, 0.8, -0.8), v(0.3, 0.8, 0.2), DARK_WOOD));
        // A shelf on the wall behind the left arm, and a plant stand beside the right arm.
        out.push(cuboid(v(0.8, 1.14, -0.93), v(0.22, 0.012, 0.07), SHELF));
        out.push(Prim {
            shape: Shape::Capsule {
                a: v(BALL.x, 0.0, BALL.z),
                b: v(BALL.x, BALL.y - marker_radius - 0.04, BALL.z),
                r: 0.012,
            },
            color: METAL,
            finish: Finish::Matte,
        });
        out.push(cuboid(
            v(BALL.x, BALL.y - marker_radius - 0.005, BALL.z),
            v(0.05, 0.005, 0.05),
            METAL,
        ));
    }
    if which.distractors {
        // Rug of the shoulders' crimson on the floor behind the person.
        out.push(cuboid(
            v(-0.85, 0.004, -0.62),
            v(0.65, 0.004, 0.37),
            f(shoulder),
        ));
        // Poster of a pink near the shoulders' hue on the wall behind the right arm.
        out.push(cuboid(
            v(-0.65, 1.58, -0.995),
            v(0.2, 0.27, 0.004),
            f(POSTER_PINK),
        ));
        // Cushion of the hands' blue on the sofa, leaning on its back.
        out.push(cuboid(v(0.87, 0.78, -0.74), v(0.15, 0.14, 0.05), f(hand)));
        // A ball of a hand marker's exact colour and size on the stand, at hand height,
        // glossy like the markers.
        out.push(Prim {
            shape: Shape::Sphere {
                c: BALL,
                r: marker_radius,
            },
            color: f(hand),
            finish: Finish::Glossy,
        });
        // A pink mug on the table and a yellow-green ball on the shelf.
        out.push(Prim {
            shape: Shape::Capsule {
                a: v(-1.05, 0.77, -0.35),
                b: v(-1.05, 0.81, -0.35),
                r: 0.04,
            },
            color: f(MUG_PINK),
            finish: Finish::Glossy,
        });
        out.push(Prim {
            shape: Shape::Sphere {
                c: GREEN_BALL.0,
                r: GREEN_BALL.1,
            },
            color: f(YELLOW_GREEN),
            finish: Finish::Glossy,
        });
    }
    if which.pole {
        let (x, z, top, r) = POLE;
        out.push(Prim {
            shape: Shape::Capsule {
                a: v(x, 0.0, z),
                b: v(x, top - r, z),
                r,
            },
            color: METAL,
            finish: Finish::Matte,
        });
    }
    out
}
