//! Rectangles and the separating-axis collision test of highway-env 1.12.1
//! (`RoadObject.polygon`, `utils.are_polygons_intersecting`, ENVS.md §2.8), operation for
//! operation, so decisions at the boundary come out as in the original.

/// A 2-D vector.
pub type Vec2 = [f64; 2];

/// A solid or non-solid rectangle on the lot: a vehicle, a wall or the goal landmark.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rect {
    /// Center.
    pub position: Vec2,
    /// Heading of the long side, in radians.
    pub heading: f64,
    /// Extent along the heading.
    pub length: f64,
    /// Extent across the heading.
    pub width: f64,
}

impl Rect {
    /// `np.sqrt(LENGTH**2 + WIDTH**2)`.
    pub fn diagonal(&self) -> f64 {
        (self.length * self.length + self.width * self.width).sqrt()
    }

    /// The closed polygon (5 points, the first repeated) of `RoadObject.polygon`.
    pub fn polygon(&self) -> [Vec2; 5] {
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        let local = [[-hl, -hw], [-hl, hw], [hl, hw], [hl, -hw]];
        let (c, s) = (self.heading.cos(), self.heading.sin());
        let mut out = [[0.0; 2]; 5];
        for (o, p) in out.iter_mut().zip(local) {
            *o = [c * p[0] + -s * p[1] + self.position[0], s * p[0] + c * p[1] + self.position[1]];
        }
        out[4] = out[0];
        out
    }
}

fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn project(polygon: &[Vec2; 5], axis: Vec2) -> (f64, f64) {
    let mut min = dot(polygon[0], axis);
    let mut max = min;
    for p in &polygon[1..] {
        let v = dot(*p, axis);
        if v < min {
            min = v;
        }
        if v > max {
            max = v;
        }
    }
    (min, max)
}

fn interval_distance(min_a: f64, max_a: f64, min_b: f64, max_b: f64) -> f64 {
    if min_a < min_b { min_b - max_a } else { min_a - max_b }
}

fn center(p: &[Vec2; 5]) -> Vec2 {
    [(((p[0][0] + p[1][0]) + p[2][0]) + p[3][0]) / 4.0, (((p[0][1] + p[1][1]) + p[2][1]) + p[3][1]) / 4.0]
}

/// The result of the separating-axis test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// The rectangles overlap now.
    pub intersecting: bool,
    /// They overlap after moving by the displacements.
    pub will_intersect: bool,
    /// The minimum translation vector that separates `a` from `b`, when `will_intersect`.
    pub translation: Vec2,
}

/// `are_polygons_intersecting(a, b, displacement_a, displacement_b)`.
pub fn polygons_intersecting(a: &[Vec2; 5], b: &[Vec2; 5], disp_a: Vec2, disp_b: Vec2) -> Contact {
    let (mut intersecting, mut will_intersect) = (true, true);
    let mut min_distance = f64::INFINITY;
    let mut axis = [0.0, 0.0];
    let rel = [disp_a[0] - disp_b[0], disp_a[1] - disp_b[1]];
    for polygon in [a, b] {
        for k in 0..4 {
            let (p1, p2) = (polygon[k], polygon[k + 1]);
            let mut normal = [-p2[1] + p1[1], p2[0] - p1[0]];
            let norm = (normal[0] * normal[0] + normal[1] * normal[1]).sqrt();
            normal = [normal[0] / norm, normal[1] / norm];
            let (mut min_a, mut max_a) = project(a, normal);
            let (min_b, max_b) = project(b, normal);
            if interval_distance(min_a, max_a, min_b, max_b) > 0.0 {
                intersecting = false;
            }
            let velocity_projection = dot(normal, rel);
            if velocity_projection < 0.0 {
                min_a += velocity_projection;
            } else {
                max_a += velocity_projection;
            }
            let distance = interval_distance(min_a, max_a, min_b, max_b);
            if distance > 0.0 {
                will_intersect = false;
            }
            if !intersecting && !will_intersect {
                // The original breaks out of this polygon's edges; nothing it computes
                // afterwards reaches the result once both flags are false.
                return Contact { intersecting, will_intersect, translation: [0.0, 0.0] };
            }
            if distance.abs() < min_distance {
                min_distance = distance.abs();
                let (ca, cb) = (center(a), center(b));
                let d = [ca[0] - cb[0], ca[1] - cb[1]];
                axis = if dot(d, normal) > 0.0 { normal } else { [-normal[0], -normal[1]] };
            }
        }
    }
    let translation = if will_intersect { [min_distance * axis[0], min_distance * axis[1]] } else { [0.0, 0.0] };
    Contact { intersecting, will_intersect, translation }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect(x: f64, y: f64, heading: f64, length: f64, width: f64) -> Rect {
        Rect { position: [x, y], heading, length, width }
    }

    #[test]
    fn overlapping_and_separate_rectangles() {
        let a = rect(0.0, 0.0, 0.0, 5.0, 2.0).polygon();
        let b = rect(4.0, 0.0, 0.0, 5.0, 2.0).polygon();
        let c = rect(10.0, 0.0, 0.0, 5.0, 2.0).polygon();
        let hit = polygons_intersecting(&a, &b, [0.0; 2], [0.0; 2]);
        assert!(hit.intersecting && hit.will_intersect);
        // The minimum translation pushes a away from b (to -x) by the 1 m overlap.
        assert!((hit.translation[0] + 1.0).abs() < 1e-12 && hit.translation[1].abs() < 1e-12);
        let miss = polygons_intersecting(&a, &c, [0.0; 2], [0.0; 2]);
        assert!(!miss.intersecting && !miss.will_intersect);
        let swept = polygons_intersecting(&a, &c, [6.0, 0.0], [0.0; 2]);
        assert!(!swept.intersecting && swept.will_intersect);
    }
}
