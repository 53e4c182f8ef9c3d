// Not compiled: the fixture of LayeringCheck.DetectsALowerLayerIncludingTheServer, a driver
// header that includes a server header, which check_layers.cmake must refuse.
#pragma once
#include "server/tools.hpp"
