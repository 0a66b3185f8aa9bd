//! Spatial (6D) algebra in MuJoCo's "com-based" convention: every vector is expressed in world
//! orientation at one reference point per tree, the subtree centre of mass of its root body.
//! Motion vectors are [angular; linear], force vectors [torque; force] (Featherstone, *Rigid
//! Body Dynamics Algorithms*, 2008, ch. 2).

use glam::{DMat3, DVec3};

/// A motion vector: angular velocity and the linear velocity of the point at the reference.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub ang: DVec3,
    pub lin: DVec3,
}

/// A force vector: torque about the reference point and force.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    pub torque: DVec3,
    pub force: DVec3,
}

impl Motion {
    pub const ZERO: Motion = Motion { ang: DVec3::ZERO, lin: DVec3::ZERO };

    pub fn scale(self, s: f64) -> Motion {
        Motion { ang: self.ang * s, lin: self.lin * s }
    }
    /// The motion cross product `self ×ₘ m`: the rate of change of `m` carried by a frame
    /// moving with `self`.
    pub fn cross_motion(self, m: Motion) -> Motion {
        Motion { ang: self.ang.cross(m.ang), lin: self.ang.cross(m.lin) + self.lin.cross(m.ang) }
    }
    /// The force cross product `self ×* f`.
    pub fn cross_force(self, f: Force) -> Force {
        Force {
            torque: self.ang.cross(f.torque) + self.lin.cross(f.force),
            force: self.ang.cross(f.force),
        }
    }
    /// The power pairing `self · f`.
    pub fn dot(self, f: Force) -> f64 {
        self.ang.dot(f.torque) + self.lin.dot(f.force)
    }
}

impl Force {
    pub const ZERO: Force = Force { torque: DVec3::ZERO, force: DVec3::ZERO };
}

/// A rigid body's spatial inertia at the reference point: mass `m`, first moment `h = m·c` for
/// the centre of mass at offset `c`, and the rotational inertia `rot` about the reference point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    pub rot: DMat3,
    pub h: DVec3,
    pub m: f64,
}

impl Default for Inertia {
    fn default() -> Self {
        Inertia::ZERO
    }
}

impl Inertia {
    pub const ZERO: Inertia = Inertia { rot: DMat3::ZERO, h: DVec3::ZERO, m: 0.0 };

    /// The inertia of a body of mass `m` whose centre of mass sits at `c` from the reference
    /// point, with rotational inertia `i_com` about its centre of mass (parallel-axis theorem).
    pub fn from_com(m: f64, c: DVec3, i_com: DMat3) -> Inertia {
        let cc = DMat3::from_cols(c * c.x, c * c.y, c * c.z);
        let rot = i_com + (DMat3::IDENTITY * c.length_squared() - cc) * m;
        Inertia { rot, h: c * m, m }
    }
    /// The momentum `I · v` of a motion.
    pub fn mul(&self, v: Motion) -> Force {
        Force {
            torque: self.rot * v.ang + self.h.cross(v.lin),
            force: v.lin * self.m - self.h.cross(v.ang),
        }
    }
}

impl std::ops::Add for Motion {
    type Output = Motion;
    fn add(self, o: Motion) -> Motion {
        Motion { ang: self.ang + o.ang, lin: self.lin + o.lin }
    }
}

impl std::ops::Add for Force {
    type Output = Force;
    fn add(self, o: Force) -> Force {
        Force { torque: self.torque + o.torque, force: self.force + o.force }
    }
}

impl std::ops::Add for Inertia {
    type Output = Inertia;
    fn add(self, o: Inertia) -> Inertia {
        Inertia { rot: self.rot + o.rot, h: self.h + o.h, m: self.m + o.m }
    }
}
