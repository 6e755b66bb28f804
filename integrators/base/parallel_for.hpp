#pragma once
// ParallelFor: a static partition of [0, n) into contiguous chunks, one per
// thread. ParallelForEach: the threads take the indices of [0, n) one at a
// time (for work items of very different cost).
//
// Each index is processed by exactly one call and results are written per
// index, so outputs are bit-identical for any thread count. The first
// exception thrown by a worker is rethrown on the calling thread.
#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace diffeoflow {

// body(begin, end, thread_index) handles indices [begin, end).
template <typename Body>
void ParallelFor(int n, int num_threads, Body&& body) {
  num_threads = std::max(1, std::min(num_threads, n));
  if (num_threads == 1) {
    if (n > 0) body(0, n, 0);
    return;
  }
  std::exception_ptr error;
  std::mutex error_mutex;
  std::vector<std::thread> threads;
  threads.reserve(num_threads);
  for (int t = 0; t < num_threads; ++t) {
    const int begin = static_cast<int>(static_cast<long long>(n) * t / num_threads);
    const int end = static_cast<int>(static_cast<long long>(n) * (t + 1) / num_threads);
    threads.emplace_back([&, begin, end, t] {
      try {
        body(begin, end, t);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    });
  }
  for (auto& thread : threads) thread.join();
  if (error) std::rethrow_exception(error);
}

// body(index) for every index of [0, n), on num_threads threads that take
// the next index as they finish one.
template <typename Body>
void ParallelForEach(int n, int num_threads, Body&& body) {
  std::atomic<int> next{0};
  ParallelFor(num_threads, num_threads, [&](int, int, int) {
    for (int i = next++; i < n; i = next++) body(i);
  });
}

}  // namespace diffeoflow
