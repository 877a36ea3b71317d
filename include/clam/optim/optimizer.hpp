#pragma once
// The optimizer slot of the trainers: a class template Optim<T> (Sgd, Adam, AdamW) with
//  - a member type Config and a constructor from it (HasOptimizerConfig);
//  - step(ParameterSet<T>&, double lr_factor): one update of a whole parameter buffer
//    (HasOptimizerStep);
//  - for trainers that checkpoint their state (Stage1Trainer): save(ck, prefix) const,
//    load(ck, prefix, const ParameterSet<T>&), and copies (it validates a checkpoint on copies
//    before it changes anything) (HasOptimizerState).
// CLAM_REQUIRE_OPTIMIZER(O, T) and CLAM_REQUIRE_RESUMABLE_OPTIMIZER(O, T) turn each missing part
// into one readable line.
#include <concepts>
#include <string>

#include "../core/parameters.hpp"
#include "../io/checkpoint.hpp"

namespace clam {

template <class O>
concept HasOptimizerConfig = requires { typename O::Config; } && std::constructible_from<O, const typename O::Config&>;
template <class O, class T>
concept HasOptimizerStep = requires(O& o, ParameterSet<T>& p, double lr_factor) { o.step(p, lr_factor); };
template <class O, class T>
concept HasOptimizerState = std::copyable<O> && requires(const O& co, O& o, Checkpoint& ck, const Checkpoint& cck, const std::string& prefix,
                                                         const ParameterSet<T>& p) {
  co.save(ck, prefix);
  o.load(cck, prefix, p);
};
template <class O, class T>
concept OptimizerFor = HasOptimizerConfig<O> && HasOptimizerStep<O, T>;
template <class O, class T>
concept ResumableOptimizerFor = OptimizerFor<O, T> && HasOptimizerState<O, T>;

namespace detail {
// An optimizer Config with the given learning rate and weight decay where it has these fields
// (the trainers' reference defaults), the rest as the optimizer's defaults.
template <class C>
C optim_defaults(double lr, double wd) {
  C c{};
  if constexpr (requires { c.lr; }) c.lr = lr;
  if constexpr (requires { c.weight_decay; }) c.weight_decay = wd;
  return c;
}
}  // namespace detail

#define CLAM_REQUIRE_OPTIMIZER(O, T)                                                                              \
  static_assert(::clam::HasOptimizerConfig<O>, #O " must define a member type Config and a constructor from it"); \
  static_assert(::clam::HasOptimizerStep<O, T>, #O " must define step(ParameterSet<T>&, double lr_factor)")
#define CLAM_REQUIRE_RESUMABLE_OPTIMIZER(O, T) \
  CLAM_REQUIRE_OPTIMIZER(O, T);                \
  static_assert(::clam::HasOptimizerState<O, T>,  \
                #O " must be copyable and define save(Checkpoint&, prefix) const and load(const Checkpoint&, prefix, const ParameterSet<T>&)")

}  // namespace clam
