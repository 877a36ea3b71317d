#pragma once
// Repeat<N, Block>: N blocks of the same type in sequence, each with its own parameters
// ("0.", "1.", ...). Stack<Block> is the same with the count taken from Config at run time, which
// is how transformer depths come from a config file. MemoryStack<Block> chains two-input blocks
// (x, memory) -> y that all read the same memory, such as TransformerDecoderLayer.
#include <string>
#include <vector>

#include "../core/error.hpp"
#include "../core/layer.hpp"

namespace clam {

namespace detail {
// The parts Stack and MemoryStack share: N blocks built from one Config, their names, their
// initialisation, and the chained forward / backward over the per-block outputs in the Cache.
template <class Block>
class BlockChain {
 public:
  using Scalar = typename Block::Scalar;
  using T = Scalar;
  struct Config {
    Index count = 1;
    typename Block::Config block{};
  };
  struct Cache {
    std::vector<typename Block::Cache> blocks;
    std::vector<Mat<T>> out;  // out[i]: output of block i < N - 1 (the last writes y)
    Mat<T> grad[2];           // input gradients of the inner blocks, alternating
  };

  explicit BlockChain(const Config& c) {
    require(c.count >= 1, "Stack/Repeat: count must be at least 1 (got " + std::to_string(c.count) + ")");
    blocks_.reserve(static_cast<std::size_t>(c.count));
    for (Index i = 0; i < c.count; ++i) blocks_.emplace_back(c.block);
    if (blocks_.front().in_features() != blocks_.front().out_features())
      throw ShapeError("Stack/Repeat: the block must keep the width");
  }
  Index in_features() const { return blocks_.front().in_features(); }
  Index out_features() const { return blocks_.back().out_features(); }
  std::size_t size() const { return blocks_.size(); }
  Block& operator[](std::size_t i) { return blocks_[i]; }

  template <class V>
  void visit_params(V&& v) {
    for (std::size_t i = 0; i < blocks_.size(); ++i) visit_scoped(blocks_[i], std::to_string(i), v);
  }
  void init(Rng& rng) {
    for (auto& b : blocks_) b.init(rng);
  }

 protected:
  // step(block, in, out, block_cache) runs one block's forward.
  template <class Step>
  void chain_forward(const Mat<T>& x, Mat<T>& y, Cache& c, Step&& step) const {
    const std::size_t n = blocks_.size();
    c.blocks.resize(n);
    c.out.resize(n);
    const Mat<T>* in = &x;
    for (std::size_t i = 0; i + 1 < n; ++i) {
      step(blocks_[i], *in, c.out[i], c.blocks[i]);
      in = &c.out[i];
    }
    step(blocks_[n - 1], *in, y, c.blocks[n - 1]);
  }
  // step(block, in, out, dout, din, block_cache) runs one block's backward, last block first.
  template <class Step>
  void chain_backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, Step&& step) {
    const std::size_t n = blocks_.size();
    const Mat<T>* g = &dy;
    int buf = 0;
    for (std::size_t i = n; i-- > 0;) {
      const Mat<T>& in = i == 0 ? x : c.out[i - 1];
      const Mat<T>& out = i == n - 1 ? y : c.out[i];
      if (i == 0) {
        step(blocks_[0], in, out, *g, dx, c.blocks[0]);
      } else {
        step(blocks_[i], in, out, *g, &c.grad[buf], c.blocks[i]);
        g = &c.grad[buf];
        buf ^= 1;
      }
    }
  }

  std::vector<Block> blocks_;
};
}  // namespace detail

template <class Block>
class Stack : public detail::BlockChain<Block> {
  CLAM_REQUIRE_LAYER(Block);
  using Base = detail::BlockChain<Block>;

 public:
  using typename Base::T, typename Base::Cache;
  using Base::Base;  // Stack(const Config&)
  void forward(const Mat<T>& x, Mat<T>& y, Cache& c, const Context& ctx) const {
    this->chain_forward(x, y, c, [&](const Block& b, const Mat<T>& in, Mat<T>& out, auto& bc) { b.forward(in, out, bc, ctx); });
  }
  void backward(const Mat<T>& x, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Cache& c, const Context& ctx) {
    this->chain_backward(x, y, dy, dx, c, [&](Block& b, const Mat<T>& in, const Mat<T>& out, const Mat<T>& g, Mat<T>* din, auto& bc) {
      b.backward(in, out, g, din, bc, ctx);
    });
  }
};

// N two-input blocks in sequence, every one reading the same memory: y = B_N(...B_1(x, m)..., m).
// Like TransformerDecoderLayer (and the modules listed under "Modules with more than one input" in
// docs/architecture.md) it is not a Layer: forward(x, memory, y, cache, ctx) and
// backward(x, memory, y, dy, dx, dmemory, cache, ctx), which ADDS every block's memory gradient
// into *dmemory (set it to zero first).
template <class Block>
class MemoryStack : public detail::BlockChain<Block> {
  using Base = detail::BlockChain<Block>;

 public:
  using typename Base::T, typename Base::Cache;
  using Base::Base;  // MemoryStack(const Config&)
  void forward(const Mat<T>& x, const Mat<T>& mem, Mat<T>& y, Cache& c, const Context& ctx) const {
    this->chain_forward(x, y, c, [&](const Block& b, const Mat<T>& in, Mat<T>& out, auto& bc) { b.forward(in, mem, out, bc, ctx); });
  }
  void backward(const Mat<T>& x, const Mat<T>& mem, const Mat<T>& y, const Mat<T>& dy, Mat<T>* dx, Mat<T>* dmem, Cache& c,
                const Context& ctx) {
    this->chain_backward(x, y, dy, dx, c, [&](Block& b, const Mat<T>& in, const Mat<T>& out, const Mat<T>& g, Mat<T>* din, auto& bc) {
      b.backward(in, mem, out, g, din, dmem, bc, ctx);
    });
  }
};

template <int N, class Block>
class Repeat : public Stack<Block> {
  static_assert(N >= 1, "Repeat<N, Block>: N must be at least 1");

 public:
  using typename Stack<Block>::Cache;
  struct Config {
    typename Block::Config block{};
  };
  explicit Repeat(const Config& c = {}) : Stack<Block>(typename Stack<Block>::Config{N, c.block}) {}
};

}  // namespace clam
