#pragma once
// PNG files for the MuJoCo tools (clam-mujoco-render) and the experiment's charts: libpng, via
// examples/common/png.hpp (encode / write as before; decode / read for checking what was written).
#include "common/png.hpp"

namespace clam::mujoco::png {

using clam::examples::png::decode;
using clam::examples::png::encode;
using clam::examples::png::Image;
using clam::examples::png::read;
using clam::examples::png::write;

}  // namespace clam::mujoco::png
