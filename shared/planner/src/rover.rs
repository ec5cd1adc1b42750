//! The rover planner: graph search on the grid (MODEL.md, "Rover planning").
