//! A pinhole camera: position, target, world up and vertical field of view.

use glam::Vec3;

/// A pinhole camera looking from `position` at `target`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position, m.
    pub position: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    /// tan(fov/2), fov the vertical field of view.
    tan_half: f32,
    width: u32,
    height: u32,
}

impl Camera {
    /// A camera at `position` looking at `target` with `up` as the world's
    /// up direction, vertical field of view `fov` (rad), for a `width` ×
    /// `height` picture. Fails when the view direction is undefined or
    /// parallel to `up`, or `fov` is outside (0, π).
    pub fn look_at(
        position: Vec3,
        target: Vec3,
        up: Vec3,
        fov: f32,
        width: u32,
        height: u32,
    ) -> Result<Camera, String> {
        let forward = (target - position)
            .try_normalize()
            .ok_or_else(|| format!("camera position {position} and target {target} coincide"))?;
        let right = forward.cross(up).try_normalize().ok_or_else(|| {
            format!("camera looks along its up direction {up} (view direction {forward})")
        })?;
        if !(fov > 0.0 && fov < std::f32::consts::PI) {
            return Err(format!("field of view {fov} rad is outside (0, π)"));
        }
        Ok(Camera {
            position,
            forward,
            right,
            up: right.cross(forward),
            tan_half: (0.5 * fov).tan(),
            width,
            height,
        })
    }

    /// Unit direction of the ray through image point (`x`, `y`) in pixels
    /// from the top-left corner (pixel centres at half-integers).
    pub fn ray_dir(&self, x: f32, y: f32) -> Vec3 {
        let h = self.height as f32;
        let sx = (2.0 * x - self.width as f32) / h * self.tan_half;
        let sy = (h - 2.0 * y) / h * self.tan_half;
        (self.forward + sx * self.right + sy * self.up).normalize()
    }

    /// Image point (pixels from the top-left) of world point `p`, or `None`
    /// when it is behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        let d = p - self.position;
        let z = d.dot(self.forward);
        if z <= 0.0 {
            return None;
        }
        let h = self.height as f32;
        let sx = d.dot(self.right) / z / self.tan_half;
        let sy = d.dot(self.up) / z / self.tan_half;
        Some((0.5 * (sx * h + self.width as f32), 0.5 * (h - sy * h)))
    }

    /// Picture size, pixels (width, height).
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The viewing direction (unit).
    pub fn forward(&self) -> Vec3 {
        self.forward
    }

    /// tan of half the vertical field of view.
    pub fn tan_half_fov(&self) -> f32 {
        self.tan_half
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_inverts_ray_directions() {
        let c = Camera::look_at(
            Vec3::new(1.0, -2.0, 1.5),
            Vec3::ZERO,
            Vec3::Z,
            0.8,
            640,
            480,
        )
        .unwrap();
        for &(x, y) in &[(0.5, 0.5), (320.0, 240.0), (600.3, 17.9)] {
            let p = c.position + c.ray_dir(x, y) * 3.0;
            let (px, py) = c.project(p).unwrap();
            assert!((px - x).abs() < 1e-3 && (py - y).abs() < 1e-3, "{px},{py}");
        }
        // The target projects to the centre.
        let (cx, cy) = c.project(Vec3::ZERO).unwrap();
        assert!((cx - 320.0).abs() < 1e-3 && (cy - 240.0).abs() < 1e-3);
    }

    #[test]
    fn degenerate_views_are_refused() {
        assert!(Camera::look_at(Vec3::ZERO, Vec3::ZERO, Vec3::Z, 0.8, 4, 4).is_err());
        assert!(Camera::look_at(Vec3::Z, Vec3::ZERO, Vec3::Z, 0.8, 4, 4).is_err());
        assert!(Camera::look_at(Vec3::X, Vec3::ZERO, Vec3::Z, 3.5, 4, 4).is_err());
    }
}
