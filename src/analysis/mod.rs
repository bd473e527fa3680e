//! Analysis stages (fragment clustering, mass distributions, damage, energy).
