//! Behaviour tests of the sph node.
