#pragma once
// A parallel loop that is safe to throw from. An exception that leaves an OpenMP region
// terminates the process, which would turn a corrupt input file into a crash instead of a
// clear message and exit code 3. ParallelFor catches every iteration's exception and rethrows
// the one of the lowest index after the loop, so the message does not depend on scheduling.

#include <exception>
#include <vector>

namespace phenopod {

template <class Body>
void ParallelFor(int count, Body body) {
  std::vector<std::exception_ptr> errors(static_cast<size_t>(count > 0 ? count : 0));
#pragma omp parallel for schedule(dynamic, 1)
  for (int i = 0; i < count; ++i) {
    try {
      body(i);
    } catch (...) {
      errors[static_cast<size_t>(i)] = std::current_exception();
    }
  }
  for (const auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace phenopod
