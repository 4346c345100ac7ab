#pragma once
// Image operations of the base layer (images are core/types.h's).
// Thread-safety: free functions, reentrant.

#include "core/types.h"

namespace spheremap {

// Grey value of an RGB image (ITU-R BT.601 weights, as OpenCV's RGB2GRAY).
ImageU8 ToGrey(const ImageU8& rgb);

}  // namespace spheremap
