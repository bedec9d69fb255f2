#pragma once
/// @file sim_spec.hpp
/// The in-process simulation a `tagvio run` source names: `sim:key=value,key=value,...`, e.g.
/// `sim:scene=scenes/table.xml,motion=handheld,duration=60,seed=1,measurement=1`. The keys are listed by
/// `tagvio run --help`; every other parameter keeps its SimConfig default.
#include <string>

#include "tagvio/sim/simulator.hpp"

namespace tagvio::sim {

/// Parse a spec (the text after `sim:`, or the whole `sim:...`) into a validated SimConfig. Throws ConfigError naming
/// the bad key or value.
SimConfig parseSimSpec(const std::string& spec);

}  // namespace tagvio::sim
