#pragma once
// A binary range coder with adaptive probabilities (the carry-less scheme of Subbotin / LZMA's
// "rc": 32-bit range, 64-bit low with a cached byte for carries). Each decision is coded with a
// BitModel that adapts towards the bits it has seen, so a decision that is nearly always the
// same costs a small fraction of a bit. Used by the depth codec's context-coded layout.

#include <cstdint>
#include <string>
#include <string_view>

namespace spheremap::mapstore {

// P(bit = 0) in 1/4096, adapted by 1/32 of the distance after each bit.
struct BitModel {
  static constexpr int kBits = 12;
  static constexpr int kShift = 5;
  uint16_t p = 1 << (kBits - 1);
};

class RangeEncoder {
 public:
  void Encode(BitModel& m, int bit) {
    const uint32_t bound = (range_ >> BitModel::kBits) * m.p;
    if (bit == 0) {
      range_ = bound;
      m.p = uint16_t(m.p + (((1 << BitModel::kBits) - m.p) >> BitModel::kShift));
    } else {
      low_ += bound;
      range_ -= bound;
      m.p = uint16_t(m.p - (m.p >> BitModel::kShift));
    }
    while (range_ < kTop) {
      range_ <<= 8;
      ShiftLow();
    }
  }
  // Ends the stream; returns the coded bytes.
  std::string Finish() {
    for (int i = 0; i < 5; ++i) ShiftLow();
    return std::move(out_);
  }

 private:
  static constexpr uint32_t kTop = 1u << 24;
  void ShiftLow() {
    if (uint32_t(low_) < 0xFF000000u || (low_ >> 32) != 0) {
      const uint8_t carry = uint8_t(low_ >> 32);
      uint8_t byte = cache_;
      do {
        out_.push_back(char(uint8_t(byte + carry)));
        byte = 0xFF;
      } while (--pending_ != 0);
      cache_ = uint8_t(low_ >> 24);
    }
    ++pending_;
    low_ = (low_ & 0x00FFFFFFu) << 8;
  }
  uint64_t low_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint8_t cache_ = 0;
  uint64_t pending_ = 1;
  std::string out_;
};

class RangeDecoder {
 public:
  explicit RangeDecoder(std::string_view in) : in_(in) {
    for (int i = 0; i < 5; ++i) code_ = (code_ << 8) | Next();
  }
  int Decode(BitModel& m) {
    const uint32_t bound = (range_ >> BitModel::kBits) * m.p;
    int bit;
    if (code_ < bound) {
      range_ = bound;
      m.p = uint16_t(m.p + (((1 << BitModel::kBits) - m.p) >> BitModel::kShift));
      bit = 0;
    } else {
      code_ -= bound;
      range_ -= bound;
      m.p = uint16_t(m.p - (m.p >> BitModel::kShift));
      bit = 1;
    }
    while (range_ < kTop) {
      range_ <<= 8;
      code_ = (code_ << 8) | Next();
    }
    return bit;
  }
  // False when the decoder read past the end of its input (a truncated or corrupt stream): the
  // encoder's five flushed bytes are always there.
  bool ok() const { return pos_ <= in_.size(); }

 private:
  static constexpr uint32_t kTop = 1u << 24;
  uint32_t Next() { return pos_ < in_.size() ? uint8_t(in_[pos_++]) : (++pos_, 0u); }
  std::string_view in_;
  size_t pos_ = 0;
  uint32_t code_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
};

}  // namespace spheremap::mapstore
