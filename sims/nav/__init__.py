"""Navigation: episode lists and geodesic distances, Habitat's measures, the egocentric map, the
map-and-plan policy and the shortest-path expert of data collection. Imports `sims.world` only
(never `sims.localization`: the policy gets a pose and a goal, not a localizer)."""
