//! Conversion of the simulator's world into a [`Scene`] (enabled once `sim` exposes it).
