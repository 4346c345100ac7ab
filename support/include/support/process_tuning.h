#pragma once
// Process-wide policies for the binaries (spheremap*, spheremapd, the benchmarks; libraries never
// call this): serve large buffers
// (blobs, images, gRPC messages of a megabyte) from the reused heap instead of fresh mmap()
// regions. Measured on the project VM (docs/PERFORMANCE.md): every fresh mmap'd buffer costs a
// page fault per 4 KiB, which made a 2.3 MB GetSphere take 25 ms instead of 1.6 ms and a bare
// gRPC stream run at 250 MB/s instead of 2 GB/s. Call once at the start of main().

#include <malloc.h>

#include <absl/synchronization/mutex.h>

namespace spheremap::support {

inline void TuneMallocForLargeBuffers() {
  mallopt(M_MMAP_THRESHOLD, 64 << 20);  // allocations below 64 MiB come from the heap
  mallopt(M_TRIM_THRESHOLD, 512 << 20); // keep up to 512 MiB of freed heap for reuse
  mallopt(M_TOP_PAD, 64 << 20);         // grow the heap in 64 MiB steps
}

// One malloc arena for the whole process, for the client (the `spheremap` CLI: the localiser's
// few threads hand megabyte images and references to each other every frame). With glibc's
// per-thread arenas the pages of those buffers went back to the kernel and were faulted in again:
// in `spheremap demo` (server in-process) page faults and the zeroing of fresh pages were ~25% of
// the localisation's CPU, and the rate went from 51-53 to 65 Hz with one arena
// (docs/PERFORMANCE.md). Not for spheremapd: a server's many threads would contend for the lock.
inline void UseOneMallocArena() { mallopt(M_ARENA_MAX, 1); }

// absl::Mutex (gRPC's locks) tracks lock order for deadlock detection in Debian's build: a debug
// aid that cost ~6% of a loaded server's cycles (perf, docs/PERFORMANCE.md). Off for binaries.
inline void TuneMutexesForProduction() { absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore); }

}  // namespace spheremap::support
