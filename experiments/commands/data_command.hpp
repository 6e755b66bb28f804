#pragma once
// The `data` subcommand's pieces, exposed for tests.
//
// CSV layout of one shape's preprocessed demonstrations (normalised units):
//   demo,index,t,x1,x2,xdot1,xdot2          header (x1..xd, xdot1..xdotd)
//   0,0,0,<x1>,<x2>,<xdot1>,<xdot2>        one row per point, demo by demo
// demo and index count from 0; reals are printed with %.17g, so reading
// them back with strtod gives the same doubles.
#include <string>
#include <vector>

#include "problems/data/demonstrations.hpp"
#include "problems/data/shape_catalog.hpp"

namespace diffeoflow {

std::string FormatDemonstrationsCsv(const DemonstrationSet& set);

// The listing printed by `diffeoflow data`: one row per shape.
std::string FormatShapeTable(const std::vector<ShapeInfo>& shapes);

}  // namespace diffeoflow
